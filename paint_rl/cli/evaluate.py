"""``paint-rl evaluate CHECKPOINT --out FILE``: score a checkpoint on the paper's two benchmarks (JSON, random baseline beside)."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from paint_rl.envs.benchmarks import evaluate_benchmarks, make_benchmark
from paint_rl.envs.data import ImageSource
from paint_rl.envs.policies import random_policy

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="checkpoint file (.pt) or run folder holding checkpoints/")
    parser.add_argument("--out", required=True, help="JSON file to write")
    parser.add_argument("--n", type=int, default=1000, help="patches per benchmark (default 1000)")
    parser.add_argument("--seed", type=int, default=1234, help="seed of the benchmark sets")
    parser.add_argument("--max-steps", type=int, default=50, help="strokes per episode")
    parser.add_argument("--t-min", type=int, default=5, help="critic condition threshold")
    parser.add_argument(
        "--images", default=None, help="image folder/file to cut from (default: held-out built-ins)"
    )
    parser.add_argument("--device", default="cpu")


def run(args: argparse.Namespace) -> int:
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import load_policy

    actor, _, cfg = load_policy(args.checkpoint, device=args.device)
    source = ImageSource.from_spec(args.images) if args.images else None
    size = int(cfg["env"]["canvas_size"])
    benchmarks = [make_benchmark(k, args.n, args.seed, source, patch_size=size) for k in (1, 2)]
    env_cfg = cfg["env"]
    common = dict(
        max_steps=args.max_steps,
        t_min=args.t_min,
        layout=env_cfg["layout"],
        obs_size=int(env_cfg["obs_size"]),
        device=args.device,
        env_kwargs=env_stroke_kwargs(env_cfg),
    )
    report = {
        "checkpoint": str(args.checkpoint),
        "n": args.n,
        "seed": args.seed,
        "max_steps": args.max_steps,
        "t_min": args.t_min,
        "policy": evaluate_benchmarks(actor, benchmarks, **common),
        "random": evaluate_benchmarks(random_policy(args.seed), benchmarks, **common),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    for who in ("policy", "random"):
        r = report[who]
        log.info(
            "%s: benchmark 1 %.2f %%, benchmark 2 %.2f %%", who, r["benchmark1/score"], r["benchmark2/score"]
        )
    log.info("wrote %s", out)
    return 0
