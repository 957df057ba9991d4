"""Is it the colours or the geometry? The deterministic policy with its own colours against the same
strokes painted in their least-squares colours.

Both benchmarks of ``paint-rl evaluate`` (held-out patches, critic condition on, t_min 5, 50 strokes)
are painted by the policy's deterministic stroke twice: once in the colour the actor writes, once
in the least-squares colour of that stroke's coverage (:class:`paint_rl.learn.search_bc.SearchPolicy`
with one proposal, no uniform candidates, ``colors="optimal"``). The gap between the rows is what
better colours alone could add; mean episode lengths show where the critic condition stopped.

    PYTHONPATH=. python bench/policy_colors.py [CHECKPOINT ...] [--n 200] [--out outputs/bench/policy_colors.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="*", default=[None], help="policies (default: the bundled one)")
    parser.add_argument("--n", type=int, default=200, help="patches per benchmark")
    parser.add_argument("--seed", type=int, default=1234, help="seed of the benchmark sets")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="outputs/bench/policy_colors.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from paint_rl.envs.benchmarks import evaluate_benchmarks, make_benchmark
    from paint_rl.learn.search_bc import SearchPolicy, decoder_for
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import load_policy

    rows = []
    print("| policy | colours | B1 | B2 | B1 strokes | B2 strokes |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for path in args.checkpoints:
        actor, _, cfg = load_policy(path)
        size = int(cfg.env.canvas_size)
        benchmarks = [make_benchmark(k, args.n, args.seed, patch_size=size) for k in (1, 2)]
        kwargs = env_stroke_kwargs(cfg.env)
        common = dict(
            max_steps=50, t_min=5, layout=cfg.env.layout, obs_size=int(cfg.env.obs_size), env_kwargs=kwargs
        )
        decoder = decoder_for(size, kwargs)
        for colors in ("own", "optimal"):
            policy = SearchPolicy(
                actor,
                decoder,
                proposals=1,
                uniform=0,
                explore=1.0,
                colors=colors,
                report_mean=False,
                brush=kwargs.get("brush"),
                alpha=float(kwargs.get("alpha", 1.0)),
                layout=cfg.env.layout,
                size=int(cfg.env.obs_size),
            )
            s = evaluate_benchmarks(policy, benchmarks, **common)
            row = {"policy": str(path or "bundled"), "colors": colors, **s}
            rows.append(row)
            print(
                f"| {row['policy']} | {colors} | {s['benchmark1/score']:.2f} | {s['benchmark2/score']:.2f} | "
                f"{s['benchmark1/length']:.1f} | {s['benchmark2/length']:.1f} |"
            )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"n": args.n, "seed": args.seed, "rows": rows}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
