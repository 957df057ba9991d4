"""The PPO phase: collector iterations, GAE, and minibatch epochs of TorchRL's ClipPPOLoss.

Everything a training scheme shares lives in one :class:`TrainState`; a phase is a function over it,
so schemes compose phases (for example rollout -> relabel -> behaviour cloning -> PPO, looped).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import SamplerWithoutReplacement
from torchrl.envs import TransformedEnv
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from paint_rl.train.collectors import build_collector

log = logging.getLogger(__name__)

__all__ = ["TrainState", "make_loss", "make_optimizer", "ppo_phase", "ppo_update"]


@dataclass
class TrainState:
    """The mutable state of a training run, shared by every phase.

    Attributes:
        actor: the ProbabilisticActor (reads ``"observation"``, writes ``"action"``).
        critic: the ValueOperator (writes ``"state_value"``).
        loss: the ClipPPOLoss over ``actor`` and ``critic``.
        optimizer: Adam over the loss module's parameters.
        scheduler: learning-rate schedule, stepped once per PPO iteration.
        env: the batched training env.
        frames: env frames collected so far (all phases).
        iteration: PPO iterations done so far.
        elapsed: training seconds before this process (from a resumed checkpoint).
        deadline: ``time.monotonic()`` after which phases stop (``None``: no wall-clock limit).
        extra: room for schemes to keep their own counters (saved in checkpoints if plain).
    """

    actor: nn.Module
    critic: nn.Module
    loss: ClipPPOLoss
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler | None
    env: TransformedEnv
    frames: int = 0
    iteration: int = 0
    elapsed: float = 0.0
    deadline: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def out_of_time(self) -> bool:
        return self.deadline is not None and time.monotonic() >= self.deadline


def make_loss(actor: nn.Module, critic: nn.Module, algo: Any) -> ClipPPOLoss:
    """TorchRL's ClipPPOLoss configured from ``cfg.algo``."""
    return ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=float(algo.clip_epsilon),
        entropy_coeff=float(algo.entropy_coeff),
        critic_coeff=float(algo.critic_coeff),
        loss_critic_type=str(algo.loss_critic_type),
        normalize_advantage=bool(algo.normalize_advantage),
    )


def make_optimizer(loss: ClipPPOLoss, cfg: Any):
    """Adam over the loss's parameters and a linear learning-rate annealing over the frame budget."""
    optimizer = torch.optim.Adam(loss.parameters(), lr=float(cfg.algo.lr))
    scheduler = None
    if cfg.algo.anneal_lr:
        iterations = max(1, math.ceil(int(cfg.algo.total_frames) / int(cfg.collector.frames_per_batch)))
        scheduler = torch.optim.lr_scheduler.LinearLR(
            optimizer, start_factor=1.0, end_factor=float(cfg.algo.lr_end_factor), total_iters=iterations
        )
    return optimizer, scheduler


def ppo_update(
    state: TrainState, data: TensorDictBase, cfg: Any, buffer: ReplayBuffer | None = None
) -> dict[str, float]:
    """GAE on a collected batch, then ``algo.epochs`` passes of minibatch ClipPPOLoss steps.

    ``buffer`` (emptied here) may be passed in to reuse its storage across iterations.
    """
    algo = cfg.algo
    if algo.reward_scale != 1.0:
        data.set(("next", "reward"), data.get(("next", "reward")) * float(algo.reward_scale))
    gae = GAE(gamma=float(algo.gamma), lmbda=float(algo.lmbda), value_network=state.critic)
    with torch.no_grad():
        gae(data)
    flat = data.reshape(-1)
    if buffer is None:
        buffer = make_buffer(flat.numel(), int(algo.minibatch_size), flat.device)
    buffer.empty()
    buffer.extend(flat)
    steps = max(1, flat.numel() // buffer.batch_size)
    sums: dict[str, float] = {}
    n = 0
    for _ in range(int(algo.epochs)):
        for _ in range(steps):
            batch = buffer.sample()
            out = state.loss(batch)
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            state.optimizer.zero_grad(set_to_none=True)
            total.backward()
            grad_norm = nn.utils.clip_grad_norm_(state.loss.parameters(), float(algo.max_grad_norm))
            state.optimizer.step()
            for key in (
                "loss_objective",
                "loss_critic",
                "loss_entropy",
                "entropy",
                "clip_fraction",
                "kl_approx",
            ):
                if key in out:
                    sums[key] = sums.get(key, 0.0) + float(out[key].detach().mean())
            sums["grad_norm"] = sums.get("grad_norm", 0.0) + float(grad_norm)
            n += 1
    metrics = {f"train/{k}": v / n for k, v in sums.items()}
    metrics["train/value_target"] = float(data["value_target"].mean())
    metrics["train/advantage_std"] = float(data["advantage"].std())
    return metrics


def make_buffer(size: int, minibatch_size: int, device) -> ReplayBuffer:
    """A buffer of one collected batch, sampled in minibatches without replacement (one epoch per pass)."""
    return ReplayBuffer(
        storage=LazyTensorStorage(size, device=device),
        sampler=SamplerWithoutReplacement(),
        batch_size=min(minibatch_size, size),
    )


def _episode_metrics(data: TensorDictBase) -> dict[str, float]:
    reward = data.get(("next", "reward"))
    metrics = {"train/reward": float(reward.mean())}
    done = data.get(("next", "done"))
    if ("next", "episode_reward") in data.keys(True) and bool(done.any()):
        returns = data.get(("next", "episode_reward"))[done]
        metrics["train/episode_return"] = 100.0 * float(returns.mean())
        metrics["train/episode_length"] = float(data.get(("next", "step_count"))[done].float().mean())
    return metrics


def ppo_phase(
    state: TrainState,
    cfg: Any,
    frames: int,
    callback: Callable[[TrainState, dict[str, float]], None] | None = None,
) -> dict[str, float]:
    """Run PPO iterations until ``frames`` more frames have been collected (or the deadline).

    Each iteration collects ``cfg.collector.frames_per_batch`` frames with the stochastic actor,
    computes GAE, runs the minibatch epochs, steps the learning-rate schedule, then calls
    ``callback(state, metrics)`` (logging, evaluation, checkpoints). The phase stops at the first
    iteration boundary where the budget is reached: with ``frames`` a multiple of the batch, exactly.

    Returns the metrics of the last iteration.
    """
    target = state.frames + int(frames)
    metrics: dict[str, float] = {}
    if frames <= 0 or state.out_of_time():
        return metrics
    collector = build_collector(cfg, state.env, state.actor)
    fpb = int(cfg.collector.frames_per_batch)
    buffer = make_buffer(fpb, int(cfg.algo.minibatch_size), cfg.device)
    try:
        t0 = time.perf_counter()
        for data in collector:
            t1 = time.perf_counter()
            state.frames += data.numel()
            metrics = _episode_metrics(data)
            state.actor.train()
            metrics.update(ppo_update(state, data, cfg, buffer))
            if state.scheduler is not None:
                metrics["train/lr"] = state.scheduler.get_last_lr()[0]
                state.scheduler.step()
            state.iteration += 1
            t2 = time.perf_counter()
            metrics["time/collect"] = t1 - t0
            metrics["time/update"] = t2 - t1
            metrics["time/fps"] = data.numel() / max(t2 - t0, 1e-9)
            if callback is not None:
                callback(state, metrics)
            if state.frames >= target or state.out_of_time():
                break
            t0 = time.perf_counter()
    finally:
        collector.shutdown()
    return metrics
