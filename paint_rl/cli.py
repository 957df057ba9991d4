"""The ``paint-rl`` command line: one sub-command per module.

Each module named in :data:`COMMANDS` exposes ``add_arguments(parser)`` and ``run(args) -> int``.
``ValueError`` and ``OSError`` raised by a command (bad input) end it with a one-line message and
exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

#: sub-command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("paint_rl.demo", "paint random strokes and write pictures of the env and its observations"),
    "paint": (
        "paint_rl.paint_cli",
        "paint an image of any size (PNG, stroke list, SVG, time-lapse, metrics)",
    ),
    "table2": (
        "paint_rl.report",
        "the paper's Table 2 from a sweep of runs: schemes, random and greedy baselines, paper numbers",
    ),
    "table3": (
        "paint_rl.table3",
        "the paper's Table 3: paint 400 x 400 patches with 1000 strokes (policy, greedy, random; paper rows)",
    ),
    "export-policy": (
        "paint_rl.train.checkpoint",
        "keep only the policy of a training checkpoint (for shipping; default: the bundled policy file)",
    ),
    "evaluate": (
        "paint_rl.evaluate",
        "score a checkpoint on the paper's two benchmarks (JSON, with a random baseline)",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="paint-rl", description="Learning to paint (LPaintB) on TorchRL.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            continue  # a command whose module this checkout does not have (yet)
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        mod.add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except (ValueError, OSError) as exc:  # bad input: a clear message and a non-zero status
        logging.getLogger("paint_rl").error("%s", exc)
        return 2


if __name__ == "__main__":
    sys.exit(main())
