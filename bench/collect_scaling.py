"""Collection frames/s for each collector backend and worker count: ``python bench/collect_scaling.py``.

Every configuration collects the same number of frames per batch (``--num-envs`` canvases per
worker, so ``--frames-per-batch`` must be a multiple of workers x num_envs) with the run's default
policy network, syncing the weights to the workers before every batch as the trainer does. The
first ``--warmup`` batches (worker start-up, first-call costs) are not timed; the start-up time of
each backend is reported separately. Prints one table and writes JSON (``--out``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from paint_rl.train.builders import build_env, build_models
from paint_rl.train.collectors import build_collector
from paint_rl.train.config import CONFIG_DIR, register_configs

CONF = CONFIG_DIR


def measure(backend: str, workers: int, args) -> dict:
    overrides = [
        f"collector={backend}",
        f"collector.frames_per_batch={args.frames_per_batch}",
        f"env.num_envs={args.num_envs}",
        f"device={args.device}",
        "out_dir=outputs/bench/tmp",
    ]
    if backend != "single":
        overrides.append(f"collector.num_workers={workers}")
    if backend == "ray":
        overrides.append(f"collector.num_cpus={args.ray_cpus}")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    torch.set_num_threads(args.threads)  # a multi-process collector may have changed it
    torch.manual_seed(0)
    env = build_env(cfg)
    actor, _ = build_models(cfg)
    t0 = time.perf_counter()
    collector = build_collector(cfg, env, actor)
    frames, timed, started = 0, 0.0, None
    try:
        t_batch = time.perf_counter()
        for i, data in enumerate(collector):
            now = time.perf_counter()
            if i == 0:
                started = now - t0  # construction and first batch
            if i >= args.warmup:
                frames += data.numel()
                timed += now - t_batch
            if i + 1 >= args.warmup + args.batches:
                break
            t_batch = time.perf_counter()
    finally:
        collector.shutdown()
    return {
        "backend": backend,
        "workers": workers,
        "frames": frames,
        "seconds": timed,
        "frames_per_s": frames / timed,
        "startup_s": started,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["single", "multiprocess", "ray"])
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--num-envs", type=int, default=32, help="canvases per worker")
    parser.add_argument("--frames-per-batch", type=int, default=1024, help="per batch, all workers")
    parser.add_argument("--batches", type=int, default=6, help="timed batches")
    parser.add_argument("--warmup", type=int, default=1, help="untimed batches first")
    parser.add_argument("--ray-cpus", type=int, default=os.cpu_count(), help="CPUs of the local Ray instance")
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads of this process (workers use 1 each)"
    )
    parser.add_argument("--out", default="outputs/bench/collect_scaling.json")
    args = parser.parse_args()
    register_configs()

    rows = []
    for backend in args.backends:
        if backend == "ray" and importlib.util.find_spec("ray") is None:
            print("ray: skipped (pip install 'paint_rl[ray]')")
            continue
        for workers in [1] if backend == "single" else args.workers:
            rows.append(measure(backend, workers, args))
            r = rows[-1]
            print(f"  {backend} x{workers}: {r['frames_per_s']:.0f} frames/s", flush=True)

    base = next((r["frames_per_s"] for r in rows if r["backend"] == "single"), None)
    print(f"\n{'backend':<14}{'workers':>8}{'frames/s':>12}{'vs single':>11}{'start-up s':>12}")
    for r in rows:
        rel = f"{r['frames_per_s'] / base:.2f}x" if base else "-"
        print(
            f"{r['backend']:<14}{r['workers']:>8}{r['frames_per_s']:>12.0f}{rel:>11}{r['startup_s']:>12.1f}"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "cpus": os.cpu_count(),
        "torch_threads_main": args.threads,
        "torch": torch.__version__,
        "machine": platform.machine(),
        "load_average": os.getloadavg(),
        **{k: v for k, v in vars(args).items() if k != "out"},
    }
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
