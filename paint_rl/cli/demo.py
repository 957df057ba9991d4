"""``paint-rl demo``: random strokes on built-in reference patches, and pictures of what the agent sees."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from paint_rl.cli.options import count
from paint_rl.envs.demo import paint_random, save_figures

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    parser.add_argument("--strokes", type=count(1), default=20, help="random strokes per canvas")
    parser.add_argument("--seed", type=count(0), default=0, help="seed of the references and the strokes")
    parser.add_argument("--episodes", type=count(1), default=4, help="canvases to show")
    parser.add_argument("--start", choices=("blank", "image"), default="blank", help="start canvas")


def run(args: argparse.Namespace) -> int:
    from paint_rl.render.files import check_writable

    check_writable(args.out, folder=True)  # before the painting
    first, last = paint_random(args.episodes, args.strokes, args.seed, args.start)
    for path in save_figures(first, last, args.out):
        log.info("wrote %s", path)
    removed = (1.0 - last["loss"] / last["initial_loss"].clamp_min(1e-12))[:, 0]
    log.info(
        "fraction of the L2 loss removed by %d random strokes: %s",
        args.strokes,
        ", ".join(f"{r:+.3f}" for r in removed.tolist()),
    )
    return 0
