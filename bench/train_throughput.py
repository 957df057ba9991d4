"""Training throughput: this PPO pipeline against Stable-Baselines3's PPO, in the same run.

Both train the paper's CNN (separate actor and critic trunks: 64 x 8x8/4, 64 x 4x4/2, 64 x 3x3/1,
FC 512) on the same stacked observation (12 x 41 x 41) of the same painting env, with the same PPO
schedule: 2048 frames per update, ``epochs`` passes of minibatches of 512.

* paint_rl: one batched :class:`~paint_rl.envs.painting_env.PaintingEnv` of ``--num-envs`` canvases, TorchRL's
  Collector, GAE and ClipPPOLoss (:func:`paint_rl.train.ppo.ppo_phase`).
* SB3: a gymnasium wrapper of the same env (one canvas per gym env) in a 16-env ``DummyVecEnv``
  (the paper's 16 parallel envs), ``PPO`` with the CNN as a custom features extractor (separate
  trunks, linear heads, a diagonal Gaussian clipped to the box: SB3's own action handling). The
  headline row uses the same schedule as paint_rl; a second row uses SB3's default epochs (10) and
  minibatch (64), which do more gradient work per frame.

Frames/s = env frames / wall time of collection plus PPO updates. Rounds alternate between the two so
that a change in the machine's load hits both. Prints a table and writes JSON.

Usage::

    PYTHONPATH=. python bench/train_throughput.py --out outputs/bench/train_throughput.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sb3_paint import make_ppo  # noqa: E402  (imports stable-baselines3 only when called)

FRAMES_PER_UPDATE = 2048
MINIBATCH = 512


def paint_rl_runner(args):
    from hydra import compose, initialize_config_dir

    from paint_rl.train.config import register_configs
    from paint_rl.train.ppo import ppo_phase
    from paint_rl.train.session import build_state

    register_configs()
    from paint_rl.train.config import CONFIG_DIR as conf

    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[
                "out_dir=outputs/bench/tmp",
                f"env.num_envs={args.num_envs}",
                f"collector.frames_per_batch={FRAMES_PER_UPDATE}",
                f"algo.epochs={args.epochs}",
                f"algo.minibatch_size={MINIBATCH}",
                f"seed={args.seed}",
            ],
        )
    torch.manual_seed(args.seed)
    state = build_state(cfg)
    split = {"collect": 0.0, "update": 0.0}

    def record(_state, metrics):
        split["collect"] += metrics["time/collect"]
        split["update"] += metrics["time/update"]

    def train(frames: int) -> dict:
        split.update(collect=0.0, update=0.0)
        t0 = time.perf_counter()
        ppo_phase(state, cfg, frames, callback=record)
        return {"seconds": time.perf_counter() - t0, **split}

    return train


def sb3_runner(args, epochs: int, batch_size: int):
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from paint_rl.envs.data import ImageSource, PatchBank
    from paint_rl.envs.painting_env import make_env

    class PaintGym(gym.Env):
        """One canvas of the painting env as a gymnasium env (stacked observation)."""

        def __init__(self, seed: int):
            self.env = make_env(1, seed=seed, layout="stacked", critic_condition=True, references=bank)
            self.observation_space = gym.spaces.Box(0.0, 1.0, (12, 41, 41), np.float32)
            self.action_space = gym.spaces.Box(0.0, 1.0, (6,), np.float32)
            self.td = None

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:
                self.env.set_seed(seed)
            self.td = self.env.reset()
            return self.td["observation"][0].numpy(), {}

        def step(self, action):
            self.td["action"] = torch.as_tensor(action, dtype=torch.float32).reshape(1, 6)
            out = self.env.step(self.td)["next"]
            self.td = out
            reward = float(out["reward"])
            return out["observation"][0].numpy(), reward, bool(out["terminated"]), bool(out["truncated"]), {}

    bank = PatchBank.build(ImageSource.builtin().split()[0], 4096, seed=args.seed)
    vec = DummyVecEnv([lambda i=i: PaintGym(args.seed + i) for i in range(16)])
    model = make_ppo(
        vec, n_steps=FRAMES_PER_UPDATE // 16, epochs=epochs, batch_size=batch_size, seed=args.seed
    )

    def train(frames: int) -> dict:
        t0 = time.perf_counter()
        model.learn(total_timesteps=frames, reset_num_timesteps=False)
        return {"seconds": time.perf_counter() - t0}

    return train


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--updates", type=int, default=2, help="PPO updates timed per round")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--num-envs", type=int, default=128, help="canvases of the batched paint_rl env")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (both pipelines)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--no-sb3-defaults", action="store_true", help="skip the row of SB3 with its own epochs/minibatch"
    )
    parser.add_argument("--out", default="outputs/bench/train_throughput.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    runners = {"paint_rl (TorchRL, batched env)": paint_rl_runner(args)}
    try:
        runners["SB3 PPO, same schedule"] = sb3_runner(args, args.epochs, MINIBATCH)
        if not args.no_sb3_defaults:
            runners["SB3 PPO, its defaults (10 epochs, batch 64)"] = sb3_runner(args, 10, 64)
    except ImportError as exc:
        print(f"stable-baselines3 is not installed ({exc}); pip install 'paint_rl[bench]'. SB3 skipped.")
    frames = args.updates * FRAMES_PER_UPDATE
    for train in runners.values():  # warm-up: one update each (allocations, kernel selection)
        train(FRAMES_PER_UPDATE)
    results = {name: [] for name in runners}
    for _ in range(args.rounds):
        for name, train in runners.items():
            results[name].append(train(frames))

    rows = {}
    for name, runs in results.items():
        seconds = sum(r["seconds"] for r in runs)
        row = {"frames": frames * len(runs), "seconds": seconds, "fps": frames * len(runs) / seconds}
        if "collect" in runs[0]:
            row["collect_seconds"] = sum(r["collect"] for r in runs)
            row["update_seconds"] = sum(r["update"] for r in runs)
        row["fps_per_round"] = [frames / r["seconds"] for r in runs]
        rows[name] = row
    names = list(rows)
    print(f"{'pipeline':46s} {'frames':>8s} {'seconds':>8s} {'frames/s':>9s}")
    for name in names:
        r = rows[name]
        print(f"{name:46s} {r['frames']:8d} {r['seconds']:8.1f} {r['fps']:9.1f}")
    report = {
        "frames_per_update": FRAMES_PER_UPDATE,
        "minibatch": MINIBATCH,
        "epochs": args.epochs,
        "threads": args.threads,
        "num_envs_paint_rl": args.num_envs,
        "num_envs_sb3": 16,
        "machine": {"cpus": torch.get_num_threads(), "platform": platform.platform()},
        "results": rows,
    }
    ours = names[0]
    report["speedup"] = {n: rows[ours]["fps"] / rows[n]["fps"] for n in names[1:]}
    for n, s in report["speedup"].items():
        print(f"paint_rl / {n}: {s:.2f}x")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
