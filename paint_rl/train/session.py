"""``Run``: the plumbing around a training run's phases (logging, progress, evaluation, checkpoints, resume)."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import RewardSum

from paint_rl.envs.benchmarks import evaluate_benchmarks
from paint_rl.render.files import write_text_atomic
from paint_rl.train.builders import (
    build_benchmarks,
    build_env,
    build_logger,
    build_models,
    env_stroke_kwargs,
    model_signature,
)
from paint_rl.train.checkpoint import check_compatible, check_policy, load_checkpoint, save_checkpoint
from paint_rl.train.ppo import TrainState, make_loss, make_optimizer

log = logging.getLogger(__name__)

__all__ = ["Run", "build_state"]

#: What a training checkpoint holds beyond the policy (a policy export lacks them).
RESUME_KEYS = ("optimizer", "frames", "iteration", "torch_rng", "env_rng")


def build_state(cfg: DictConfig) -> TrainState:
    """Env, actor, critic, loss, optimiser and schedule of a fresh run."""
    env = build_env(cfg)
    env.append_transform(RewardSum())  # episode returns for train/episode_return
    actor, critic = build_models(cfg)
    loss = make_loss(actor, critic, cfg.algo)
    optimizer, scheduler = make_optimizer(loss, cfg)
    state = TrainState(actor, critic, loss, optimizer, scheduler, env)
    if cfg.algo.max_minutes is not None:
        state.deadline = time.monotonic() + 60.0 * float(cfg.algo.max_minutes)
    return state


class Run:
    """The plumbing around the phases: logging, progress bar, evaluation, checkpoints, resume."""

    def __init__(self, cfg: DictConfig):
        self.cfg = cfg
        self.out_dir = Path(cfg.out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if cfg.threads:
            torch.set_num_threads(int(cfg.threads))
        torch.manual_seed(int(cfg.seed))
        self.state = build_state(cfg)
        self.logger = build_logger(cfg, str(self.out_dir))
        self.benchmarks = build_benchmarks(cfg)
        self.last_eval: dict[str, float] = {}
        self.history: list[dict[str, float]] = []
        self.started = time.monotonic()
        self.bar = None
        if cfg.resume:
            self.resume(cfg.resume)
        if cfg.logger.progress_bar:
            from paint_rl.render.progress import progress_bar

            self.bar = progress_bar(int(cfg.algo.total_frames), "frame", initial=self.state.frames)

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / "checkpoints" / "last.pt"

    def save(self) -> Path:
        s = self.state
        payload = {
            "actor": s.actor.state_dict(),
            "critic": s.critic.state_dict(),
            "optimizer": s.optimizer.state_dict(),
            "scheduler": None if s.scheduler is None else s.scheduler.state_dict(),
            "frames": int(s.frames),
            "iteration": int(s.iteration),
            "elapsed": float(s.elapsed + time.monotonic() - self.started),
            "extra": dict(s.extra),
            "config": OmegaConf.to_yaml(self.cfg, resolve=True),
            "signature": model_signature(self.cfg),
            "torch_rng": torch.get_rng_state(),
            "env_rng": s.env.base_env.rng.get_state(),
            "history": list(self.history),
        }
        path = save_checkpoint(self.checkpoint_path, payload)
        log.debug("checkpoint %s at %d frames", path, s.frames)
        return path

    def resume(self, where: str | Path) -> None:
        data = load_checkpoint(where)
        check_policy(data, where)  # the painter's checks: actor, critic, config, finite weights, shapes
        check_compatible(data, model_signature(self.cfg), where)
        missing = [k for k in RESUME_KEYS if k not in data]
        if missing:
            raise ValueError(
                f"{where}: cannot resume from it: it holds no {', '.join(missing)} (a policy export, "
                "not a training checkpoint)"
            )
        s = self.state
        try:
            s.actor.load_state_dict(data["actor"])
            s.critic.load_state_dict(data["critic"])
            s.optimizer.load_state_dict(data["optimizer"])
        except (RuntimeError, ValueError, KeyError) as exc:
            raise ValueError(f"{where}: the checkpoint does not fit this run ({exc})") from None
        if s.scheduler is not None and data.get("scheduler") is not None:
            s.scheduler.load_state_dict(data["scheduler"])
        s.frames = int(data["frames"])
        s.iteration = int(data["iteration"])
        s.elapsed = float(data.get("elapsed", 0.0))
        if s.deadline is not None:  # the wall-clock budget counts the segments before this one
            s.deadline -= s.elapsed
        s.extra.update(data.get("extra", {}))
        self.history = list(data.get("history", []))
        torch.set_rng_state(data["torch_rng"])
        s.env.base_env.rng.set_state(data["env_rng"])
        trim_csv_logs(self.out_dir, s.frames)
        log.info("resumed from %s at %d frames, iteration %d", where, s.frames, s.iteration)

    # ------------------------------------------------------------------ evaluation and logging
    def evaluate(self) -> dict[str, float]:
        e, env = self.cfg.eval, self.cfg.env
        t0 = time.perf_counter()
        scores = evaluate_benchmarks(
            self.state.actor,
            self.benchmarks,
            max_steps=int(e.max_steps),
            t_min=int(e.t_min),
            report_steps=tuple(e.report_steps),
            layout=env.layout,
            obs_size=int(env.obs_size),
            device=self.cfg.device,
            env_kwargs=env_stroke_kwargs(env),
        )
        self.last_eval = {f"eval/{k}": v for k, v in scores.items()}
        self.last_eval["time/eval"] = time.perf_counter() - t0
        row = {"frames": self.state.frames, "iteration": self.state.iteration, **self.last_eval}
        row["time/elapsed"] = self.state.elapsed + time.monotonic() - self.started
        self.history.append(row)
        self.log_metrics(self.last_eval)
        log.info(
            "eval at %d frames: benchmark 1 %.2f %%, benchmark 2 %.2f %%",
            self.state.frames,
            scores["benchmark1/score"],
            scores["benchmark2/score"],
        )
        return self.last_eval

    def log_metrics(self, metrics: dict[str, float]) -> None:
        if self.logger is not None:
            for key, value in metrics.items():
                self.logger.log_scalar(key, float(value), step=self.state.frames)

    def on_iteration(self, state: TrainState, metrics: dict[str, float]) -> None:
        """Called by a phase after each iteration: log, update the bar, evaluate, checkpoint."""
        metrics["time/elapsed"] = state.elapsed + time.monotonic() - self.started
        self.log_metrics(metrics)
        every_eval, every_ckpt = int(self.cfg.eval.every), int(self.cfg.checkpoint_every)
        if every_eval > 0 and state.iteration % every_eval == 0:
            self.evaluate()
        if every_ckpt > 0 and state.iteration % every_ckpt == 0:
            self.save()
        if self.bar is not None:
            self.bar.n = min(state.frames, self.bar.total)
            post = {"fps": f"{metrics['time/fps']:.0f}"}
            if self.last_eval:
                post["B1"] = f"{self.last_eval['eval/benchmark1/score']:.1f}"
                post["B2"] = f"{self.last_eval['eval/benchmark2/score']:.1f}"
            self.bar.set_postfix(post, refresh=True)

    def remaining_frames(self) -> int:
        """Frames left to the budget, rounded up to whole collector batches."""
        fpb = int(self.cfg.collector.frames_per_batch)
        total = math.ceil(int(self.cfg.algo.total_frames) / fpb) * fpb
        return max(0, total - self.state.frames)

    def finish(self) -> dict[str, float]:
        last = self.history[-1] if self.history else {}
        if last.get("frames") != self.state.frames:
            self.evaluate()
        elif not self.last_eval:  # resumed at the end of the budget: report the stored evaluation
            self.last_eval = {k: v for k, v in last.items() if k.startswith(("eval/", "time/eval"))}
        self.save()
        if self.bar is not None:
            self.bar.close()
        metrics = {"frames": float(self.state.frames), "iteration": float(self.state.iteration)}
        metrics.update(self.last_eval)
        return metrics


def trim_csv_logs(out_dir: Path, frames: int) -> int:
    """Drop the CSV log rows past ``frames`` (what a killed segment logged after its last checkpoint).

    The resumed segment logs those iterations again; without the trim they would appear twice.
    Returns the number of rows dropped.
    """
    dropped = 0
    for path in Path(out_dir).glob("logs/**/scalars/**/*.csv"):
        rows = path.read_text().splitlines()
        kept = [r for r in rows if r and float(r.split(",", 1)[0]) <= frames]
        if len(kept) != len(rows):
            dropped += len(rows) - len(kept)
            write_text_atomic(path, "".join(r + "\n" for r in kept))  # a crash here keeps the old log
    if dropped:
        log.info("dropped %d CSV log rows past frame %d (logged after the last checkpoint)", dropped, frames)
    return dropped
