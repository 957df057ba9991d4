"""Frames per second of the painting env: PaintingEnv (TorchRL, batched) against the Gymnasium env.

A frame is one stroke on one canvas: the env step plus the observation transform, random actions,
automatic resets included (episodes of ``max_steps = 50`` strokes on built-in references). The
TorchRL env runs at several batch sizes through ``step_and_maybe_reset``, eagerly and compiled
(``make_env(compile=True)``; compiling is excluded from the timing, ``--compile off`` skips it); the
Gymnasium env runs as 16 copies inside ``gymnasium.vector.SyncVectorEnv`` (the paper trained on 16
vectorised envs).

Configurations are measured in interleaved rounds (``--repeats``) so that a burst of load on a
shared machine hits all of them alike; the table gives the median and the best round.

    PYTHONPATH=. python bench/env_throughput.py --seconds 3 --out outputs/bench/env_throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch

from paint_rl.envs.painting_env import COMPILE_WARMUP, make_env


def torchrl_runner(batch: int, seed: int = 0, compile: bool = False):
    env = make_env(batch, seed=seed, compile=compile)
    g = torch.Generator().manual_seed(seed)
    state = {"td": env.reset()}

    def step(n: int) -> int:
        td = state["td"]
        for _ in range(n):
            td["action"] = torch.rand(batch, 6, generator=g)
            _, td = env.step_and_maybe_reset(td)
        state["td"] = td
        return n * batch

    return step


def gym_runner(copies: int, seed: int = 0):
    import gymnasium

    from paint_rl.envs.gym_env import ENV_ID, register_envs

    register_envs()
    envs = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(ENV_ID) for _ in range(copies)])
    envs.reset(seed=seed)
    envs.action_space.seed(seed)

    def step(n: int) -> int:
        for _ in range(n):
            envs.step(envs.action_space.sample())
        return n * copies

    return step


def measure(step, seconds: float) -> float:
    """Frames per second of ``step`` over about ``seconds`` (in chunks, to bound the timer overhead)."""
    step(5)  # warm-up
    frames, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        frames += step(10)
    return frames / elapsed


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--seconds", type=float, default=3.0, help="measuring time per configuration and round"
    )
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16, 256])
    parser.add_argument("--gym-copies", type=int, default=16, help="copies in the SyncVectorEnv (0: skip)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    parser.add_argument(
        "--compile",
        choices=("off", "on", "both"),
        default="both",
        help="PaintingEnv eager, through torch.compile (make_env(compile=True)), or both side by side",
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/bench/env_throughput.json"))
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    load_at_start = os.getloadavg()

    modes = {"off": [False], "on": [True], "both": [False, True]}[args.compile]
    runners = {}
    for b in args.batch_sizes:
        for compiled in modes:
            name = f"PaintingEnv B={b}" + (" compiled" if compiled else "")
            runners[name] = (b, torchrl_runner(b, compile=compiled))
            if compiled:
                # Compiling (the step, then the reset path at the first episode end) is excluded
                # from the timing: past the first episode, no call recompiles.
                t0 = time.perf_counter()
                runners[name][1](COMPILE_WARMUP + 60)
                print(f"{name}: compiled in {time.perf_counter() - t0:.1f} s", flush=True)
    if args.gym_copies:
        name = f"gymnasium SyncVectorEnv x{args.gym_copies}"
        runners[name] = (args.gym_copies, gym_runner(args.gym_copies))
    rounds: dict[str, list[float]] = {name: [] for name in runners}
    for _ in range(args.repeats):
        for name, (_, step) in runners.items():
            rounds[name].append(measure(step, args.seconds))

    rows = []
    for name, (batch, _) in runners.items():
        fps = rounds[name]
        med = statistics.median(fps)
        rows.append(
            {
                "config": name,
                "frames_per_call": batch,
                "fps_median": med,
                "fps_best": max(fps),
                "fps_rounds": fps,
                "ms_per_call": 1000.0 * batch / med,
            }
        )
    print(f"{'configuration':<32} {'frames/s (median)':>18} {'best':>10} {'ms/call':>9}")
    for r in rows:
        print(f"{r['config']:<32} {r['fps_median']:>18,.0f} {r['fps_best']:>10,.0f} {r['ms_per_call']:>9.3f}")
    result = {
        "benchmark": "env_throughput",
        "command": "PYTHONPATH=. python bench/env_throughput.py " + " ".join(argv or []),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "torch": torch.__version__,
            "threads": torch.get_num_threads(),
            "cpu_count": os.cpu_count(),
            # Other jobs on a shared machine slow every configuration: the load says how busy it was.
            "load_average_1_5_15min_at_start": load_at_start,
            "load_average_1_5_15min_at_end": os.getloadavg(),
        },
        "settings": vars(args) | {"out": str(args.out)},
        "results": rows,
    }
    by_name = {r["config"]: r for r in rows}
    gym = next((r for r in rows if r["config"].startswith("gymnasium")), None)
    for suffix, tag in (("", ""), (" compiled", "_compiled")):
        big = by_name.get("PaintingEnv B=256" + suffix)
        if big:
            result[f"target_50k_at_B256{tag}_met"] = big["fps_median"] >= 50_000
        if big and gym:
            ratio = big["fps_median"] / gym["fps_median"]
            result[f"ratio_B256{tag}_vs_gym_vector"] = ratio
            result[f"target_10x{tag}_met"] = ratio >= 10
            print(f"{big['config']} / {gym['config']}: {ratio:.1f}x")
    eager, compiled = by_name.get("PaintingEnv B=256"), by_name.get("PaintingEnv B=256 compiled")
    if eager and compiled:
        result["compiled_speedup_B256"] = compiled["fps_median"] / eager["fps_median"]
        print(f"PaintingEnv B=256 compiled / eager: {result['compiled_speedup_B256']:.2f}x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    start = ", ".join(f"{x:.2f}" for x in load_at_start)
    print(f"load average (1, 5, 15 min): {start} at the start, {load} at the end ({os.cpu_count()} CPUs)")
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
