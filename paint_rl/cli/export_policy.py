"""``paint-rl export-policy CHECKPOINT --out FILE``: keep only the policy of a training checkpoint."""

from __future__ import annotations

import logging

from paint_rl.train.checkpoint import BUNDLED_POLICY, export_policy

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    """``paint-rl export-policy CHECKPOINT --out FILE``."""
    parser.add_argument("checkpoint", help="a training checkpoint file or run folder")
    parser.add_argument("--out", default=str(BUNDLED_POLICY), help=f"output file (default {BUNDLED_POLICY})")


def run(args) -> int:
    out = export_policy(args.checkpoint, args.out)
    log.info("wrote the policy of %s to %s (%.1f MB)", args.checkpoint, out, out.stat().st_size / 1e6)
    return 0
