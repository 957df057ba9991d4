"""Check the CUDA path on a GPU machine: ``python bench/cuda_check.py`` (writes JSON, see ``--out``).

1. Env stepping (random actions) on CPU and on CUDA at a few batch sizes, frames/s.
2. Collection with the default policy network on CUDA (``collector=single``), frames/s.
3. A few PPO iterations of ``train.py``'s run on ``device=cuda``, checking that the env, the
   networks and the collected batches live on the GPU, then the end-of-run evaluation.

Without a CUDA device it exits at once with status 1 and says so.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from paint_rl.train.builders import build_env, build_models
from paint_rl.train.collectors import build_collector
from paint_rl.train.config import CONFIG_DIR, register_configs
from paint_rl.train.ppo import ppo_phase
from paint_rl.train.session import Run

CONF = CONFIG_DIR


def config(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=["logger=none", "logger.progress_bar=false", *overrides])


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def env_fps(device: str, num_envs: int, steps: int) -> float:
    env = build_env(config(f"env.num_envs={num_envs}", f"device={device}", "out_dir=outputs/bench/tmp"))
    td = env.reset()
    gen = torch.Generator(device=device).manual_seed(0)
    for i in range(steps + 5):  # 5 untimed warm-up steps
        if i == 5:
            sync(device)
            t0 = time.perf_counter()
        td.set("action", torch.rand((num_envs, 6), generator=gen, device=device))
        _, td = env.step_and_maybe_reset(td)
    sync(device)
    return num_envs * steps / (time.perf_counter() - t0)


def collector_fps(device: str, num_envs: int, batches: int) -> float:
    cfg = config(
        f"env.num_envs={num_envs}",
        f"collector.frames_per_batch={num_envs * 16}",
        f"device={device}",
        "out_dir=outputs/bench/tmp",
    )
    env = build_env(cfg)
    actor, _ = build_models(cfg)
    collector = build_collector(cfg, env, actor)
    frames = 0
    try:
        for i, data in enumerate(collector):
            if i == 0:
                assert data.device.type == torch.device(device).type, data.device
                sync(device)
                t0 = time.perf_counter()
            else:
                frames += data.numel()
            if i == batches:
                break
    finally:
        collector.shutdown()
    sync(device)
    return frames / (time.perf_counter() - t0)


def ppo_check(out_dir: Path, iterations: int, device: str) -> dict:
    fpb = 128 * 16
    cfg = config(
        f"device={device}",
        "env.num_envs=128",
        f"collector.frames_per_batch={fpb}",
        f"algo.total_frames={fpb * iterations}",
        "eval.n=50",
        "eval.every=0",
        "eval.at_start=false",
        f"out_dir={out_dir}",
    )
    r = Run(cfg)
    s = r.state
    on_gpu = {
        "env": s.env.device.type,
        "actor": next(s.actor.parameters()).device.type,
        "critic": next(s.critic.parameters()).device.type,
    }
    rows = []

    def callback(state, metrics):
        rows.append({k: metrics[k] for k in ("time/collect", "time/update", "time/fps")})
        r.on_iteration(state, metrics)

    t0 = time.perf_counter()
    ppo_phase(s, cfg, r.remaining_frames(), callback=callback)
    sync(device)
    train_s = time.perf_counter() - t0
    final = r.finish()
    return {
        "devices": on_gpu,
        "iterations": rows,
        "frames": final["frames"],
        "train_seconds": train_s,
        "frames_per_s": final["frames"] / train_s,
        "eval_seconds": final.get("time/eval"),
        "benchmark2_score": final.get("eval/benchmark2/score"),
        "max_memory_allocated_mib": torch.cuda.max_memory_allocated() / 2**20 if device != "cpu" else None,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", type=int, default=[128, 1024, 4096], help="env batch sizes")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--iterations", type=int, default=4, help="PPO iterations on CUDA")
    parser.add_argument("--out", default="outputs/bench/cuda_check.json")
    parser.add_argument(
        "--device", default="cuda", help="'cpu' runs the same steps on the CPU (to check the script itself)"
    )
    args = parser.parse_args()
    dev = args.device
    if dev.startswith("cuda") and not torch.cuda.is_available():
        print(
            f"no CUDA device: torch {torch.__version__} reports torch.cuda.is_available() == False; "
            "run this on a GPU machine with a CUDA build of torch",
            file=sys.stderr,
        )
        return 1
    register_configs()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    gpu = torch.cuda.get_device_name(0) if dev.startswith("cuda") else None
    result: dict = {"device": dev, "gpu": gpu, "torch": torch.__version__, "env": [], "collector": []}
    print(f"{'what':<12}{'num_envs':>9}{'cpu f/s':>12}{dev + ' f/s':>12}{'speed-up':>10}")
    for n in args.sizes:
        cpu, gpu = env_fps("cpu", n, args.steps), env_fps(dev, n, args.steps)
        result["env"].append({"num_envs": n, "cpu_fps": cpu, "cuda_fps": gpu})
        print(f"{'env.step':<12}{n:>9}{cpu:>12.0f}{gpu:>12.0f}{gpu / cpu:>9.1f}x", flush=True)
    for n in args.sizes[:2]:
        cpu, gpu = collector_fps("cpu", n, 3), collector_fps(dev, n, 3)
        result["collector"].append({"num_envs": n, "cpu_fps": cpu, "cuda_fps": gpu})
        print(f"{'collector':<12}{n:>9}{cpu:>12.0f}{gpu:>12.0f}{gpu / cpu:>9.1f}x", flush=True)
    result["ppo"] = ppo_check(out.parent / "cuda_check_run", args.iterations, dev)
    p = result["ppo"]
    print(
        f"PPO on {dev}: {p['frames']:.0f} frames in {p['train_seconds']:.1f} s ({p['frames_per_s']:.0f} f/s)"
    )
    print(f"devices: {p['devices']}, peak memory {p['max_memory_allocated_mib']} MiB")
    bad = {k: v for k, v in p["devices"].items() if v != torch.device(dev).type}
    result["ok"] = not bad
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    if bad:
        print(f"not on {dev}: {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
