"""Learned search at run time: benchmark score and strokes/s against the number of proposals K.

For each K, the policy's mean and K - 1 samples of its Gaussian are scored exactly (one-step loss
decrease, the greedy search's closed forms, own and least-squares colour) and the best is painted
(``paint_rl.learn.search_bc.proposal_policy``; K = 1 is the deterministic policy), with the
painter's temperature and retries unless ``--temperature`` / ``--retries`` say otherwise (until
2026-12-17 night this bench drew at temperature 1 and never retried). Both benchmarks of
``paint-rl evaluate`` (held-out patches, critic condition on, t_min 5, 50 strokes) are painted
with each K, timed, on one torch thread; the greedy search (k = 64) is the reference row.

Speed is measured apart from the score, as the runtime painter paints: ``--speed-batch`` canvases
(Benchmark 1 start states) stepped ``--speed-steps`` times with every canvas painting every step,
strokes/s = canvases x steps / seconds (the benchmark loop itself runs until its longest episode
ends, which would charge a better painter for its longer episodes).

Quality per second = mean benchmark score x strokes/s. The K that maximises it is printed as the
recommended default (``paint_rl.painter.agents.DEFAULT_PROPOSALS``).

    PYTHONPATH=. python bench/proposals.py [--checkpoint paint_rl/assets/policy.pt] [--ks 1,2,4,8,16,32]
        [--n 200] [--temperature T] [--retries R] [--out outputs/bench/proposals.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="policy checkpoint (default: the bundled policy)")
    parser.add_argument("--ks", default="1,2,4,8,16,32", help="proposal counts K")
    parser.add_argument("--n", type=int, default=200, help="patches per benchmark")
    parser.add_argument("--seed", type=int, default=1234, help="seed of the benchmark sets")
    parser.add_argument("--greedy-k", type=int, default=64, help="greedy reference row (0: none)")
    parser.add_argument(
        "--temperature", type=float, default=None, help="proposals' scale times this (default: the painter's)"
    )
    parser.add_argument(
        "--retries", type=int, default=None, help="search again where all K lose (default: the painter's)"
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--speed-batch", type=int, default=256, help="canvases of the speed loop")
    parser.add_argument("--speed-steps", type=int, default=20, help="strokes per canvas of the speed loop")
    parser.add_argument("--out", default="outputs/bench/proposals.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from paint_rl.envs.benchmarks import evaluate_benchmarks, make_benchmark
    from paint_rl.envs.greedy import GreedyPolicy
    from paint_rl.learn.search_bc import proposal_policy
    from paint_rl.painter.agents import DEFAULT_RETRIES, DEFAULT_TEMPERATURE
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import load_policy

    temperature = DEFAULT_TEMPERATURE if args.temperature is None else args.temperature
    retries = DEFAULT_RETRIES if args.retries is None else args.retries
    print(f"temperature {temperature:g}, retries {retries} (K > 1)")
    actor, _, cfg = load_policy(args.checkpoint)
    env_cfg = cfg["env"]
    size = int(env_cfg["canvas_size"])
    benchmarks = [make_benchmark(k, args.n, args.seed, patch_size=size) for k in (1, 2)]
    common = dict(
        max_steps=50,
        t_min=5,
        layout=env_cfg["layout"],
        obs_size=int(env_cfg["obs_size"]),
        env_kwargs=env_stroke_kwargs(env_cfg),
    )
    painters = []
    for k in (int(x) for x in args.ks.split(",")):
        policy = proposal_policy(
            actor,
            k,
            canvas_size=size,
            env_kwargs=common["env_kwargs"],
            layout=env_cfg["layout"],
            size=int(env_cfg["obs_size"]),
            seed=0,
            temperature=temperature,
            retries=retries,
        )
        painters.append((f"policy K={k}", k, policy))
    if args.greedy_k:
        painters.append((f"greedy k={args.greedy_k}", None, GreedyPolicy(k=args.greedy_k, seed=0)))

    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    from paint_rl.envs.painting_env import make_env

    speed_set = make_benchmark(1, args.speed_batch, args.seed + 7, patch_size=size)
    speed_env = make_env(
        args.speed_batch,
        layout=env_cfg["layout"],
        obs_size=int(env_cfg["obs_size"]),
        canvas_size=size,
        max_steps=args.speed_steps + 1,
        critic_condition=False,
        references="builtin",
        n_patches=64,
        **common["env_kwargs"],
    )

    @torch.no_grad()
    def speed(policy) -> float:
        state = TensorDict(
            target=speed_set.target,
            canvas=speed_set.canvas,
            position=speed_set.position,
            batch_size=[args.speed_batch],
        )
        td = speed_env.reset(state, set_state=True)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            policy(td.clone())  # warm-up
            t0 = time.perf_counter()
            for _ in range(args.speed_steps):
                td = step_mdp(speed_env.step(policy(td)))
        return args.speed_batch * args.speed_steps / (time.perf_counter() - t0)

    rows = []
    for name, k, policy in painters:
        t0 = time.perf_counter()
        scores = evaluate_benchmarks(policy, benchmarks, **common)
        seconds = time.perf_counter() - t0
        strokes = sum(scores[f"{b.name}/length"] * len(b) for b in benchmarks)
        mean = 0.5 * (scores["benchmark1/score"] + scores["benchmark2/score"])
        rate = speed(policy)
        rows.append(
            {
                "painter": name,
                "k": k,
                "benchmark1": scores["benchmark1/score"],
                "benchmark2": scores["benchmark2/score"],
                "benchmark1@10": scores["benchmark1/score@10"],
                "benchmark2@10": scores["benchmark2/score@10"],
                "mean": mean,
                "strokes": strokes,
                "seconds": seconds,
                "strokes_per_s": rate,
                "quality_per_s": mean * rate,
            }
        )
        print(
            f"{name}: B1 {rows[-1]['benchmark1']:.2f}, B2 {rows[-1]['benchmark2']:.2f}, {rate:.0f} strokes/s",
            flush=True,
        )

    learned = [r for r in rows if r["k"] is not None]
    best = max(learned, key=lambda r: r["quality_per_s"])
    print()
    print(
        "| painter | Benchmark 1 | Benchmark 2 | B1 @10 | B2 @10 | benchmark strokes | benchmark s | strokes/s | score x strokes/s |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(
            f"| {r['painter']} | {r['benchmark1']:.2f} | {r['benchmark2']:.2f} | {r['benchmark1@10']:.2f} | "
            f"{r['benchmark2@10']:.2f} | {r['strokes']:.0f} | {r['seconds']:.1f} | {r['strokes_per_s']:.0f} | "
            f"{r['quality_per_s']:.0f} |"
        )
    print(f"\nbest quality per second: K = {best['k']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    report = {
        "checkpoint": str(args.checkpoint or "bundled"),
        "n": args.n,
        "seed": args.seed,
        "threads": args.threads,
        "temperature": temperature,
        "retries": retries,
        "speed_batch": args.speed_batch,
        "speed_steps": args.speed_steps,
        "rows": rows,
        "best_k": best["k"],
    }
    out.write_text(json.dumps(report, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
