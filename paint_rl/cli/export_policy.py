"""``paint-rl export-policy CHECKPOINT --out FILE``: keep only the policy of a training checkpoint.

The checkpoint is loaded and checked exactly as ``paint-rl paint`` loads it; a checkpoint the
painter would refuse (no actor, NaN weights, wrong shapes, a bad config) is refused here, and
nothing is written. The output file must be named (``--out FILE``); the policy shipped inside the
package is replaced only with ``--bundled``.
"""

from __future__ import annotations

import logging
from pathlib import Path

from paint_rl.render.files import check_writable
from paint_rl.train.checkpoint import BUNDLED_POLICY, export_policy

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    """``paint-rl export-policy CHECKPOINT (--out FILE | --bundled)``."""
    parser.add_argument("checkpoint", help="a training checkpoint file or run folder")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", default=None, help="output file")
    where.add_argument(
        "--bundled",
        action="store_true",
        help=f"replace the policy shipped inside the package ({BUNDLED_POLICY}), which plain "
        "'paint-rl paint' uses",
    )


def run(args) -> int:
    out = BUNDLED_POLICY if args.bundled else Path(args.out)
    if out.is_dir():
        raise ValueError(f"{out}: is a folder; --out takes a file name (e.g. {out / 'policy.pt'})")
    check_writable(out, "--bundled" if args.bundled else "--out")  # before the checkpoint is read
    out = export_policy(args.checkpoint, out)
    log.info("wrote the policy of %s to %s (%.1f MB)", args.checkpoint, out, out.stat().st_size / 1e6)
    return 0
