"""The search phase of ``algo=search`` over the trainer's :class:`~paint_rl.train.ppo.TrainState`.

Collector iterations of :class:`~paint_rl.learn.search_bc.SearchPolicy`, GAE value targets, a
replay buffer of recent states and minibatch updates of
:class:`~paint_rl.learn.search_bc.SearchCloneLoss` (see :mod:`paint_rl.learn.search_bc`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import torch

from paint_rl.learn.gain import GainAscentLoss
from paint_rl.learn.search_bc import SearchCloneLoss, SearchPolicy

log = logging.getLogger(__name__)

__all__ = ["annealed_lr", "make_gain_loss", "make_search_policy", "search_phase"]


def annealed_lr(start: float, end: float, state, begin: tuple[int, float], frames: int) -> float:
    """The learning rate ``start -> end``, linear in the phase's progress: the larger of the share
    of its ``frames`` collected since ``begin = (frames, time.monotonic())`` and, with a deadline
    (``state.deadline``), the share of the time from ``begin`` to it that has passed."""
    done = (state.frames - begin[0]) / max(1, frames)
    if state.deadline is not None and state.deadline > begin[1]:
        done = max(done, (time.monotonic() - begin[1]) / (state.deadline - begin[1]))
    done = min(1.0, max(0.0, done))
    return start + (end - start) * done


def make_search_policy(state, cfg: Any, *, seed: int) -> SearchPolicy:
    """The training search of ``cfg.algo`` over the run's actor (and critic) on the run's env."""
    a = cfg.algo
    return SearchPolicy.from_env(
        state.actor,
        state.env,
        proposals=int(a.search_proposals),
        uniform=int(a.search_uniform),
        explore=float(a.search_explore),
        colors=str(a.search_colors),
        temperature=float(a.search_temperature),
        sampling=str(a.search_sampling),
        near=float(a.search_near),
        critic=state.critic,
        value_weight=float(a.search_value_weight),
        gamma=float(a.gamma),
        layout=str(cfg.env.layout),
        size=int(cfg.env.obs_size),
        seed=seed,
    )


def make_gain_loss(state, cfg: Any) -> GainAscentLoss | None:
    """The gain-ascent term of ``cfg.algo`` on the run's env (None when ``search_gain_weight`` is 0)."""
    a = cfg.algo
    weight = float(a.search_gain_weight)  # ranges checked with the others (train.validation)
    if weight == 0:
        return None
    base = getattr(state.env, "base_env", state.env)
    return GainAscentLoss(
        state.actor,
        base.decoder,
        brush=base.brush,
        alpha=base.alpha,
        weight=weight,
        hinge=float(a.search_gain_hinge),
        margin=float(a.search_gain_margin),
        scale=str(a.get("search_gain_scale", "initial")),
    )


def search_phase(
    state,
    cfg: Any,
    frames: int,
    callback: Callable[[Any, dict[str, float]], None] | None = None,
    *,
    optimizer: torch.optim.Optimizer | None = None,
) -> dict[str, float]:
    """Search-improved cloning until ``frames`` more env frames (or the deadline).

    Each iteration collects ``cfg.collector.frames_per_batch`` frames with :class:`SearchPolicy`
    (TorchRL's ``Collector``), computes GAE value targets of the executed rewards with the critic,
    adds the batch to a FIFO replay buffer of ``algo.search_buffer`` states, then takes
    ``algo.search_updates`` Adam steps of :class:`SearchCloneLoss` on minibatches of
    ``algo.search_batch_size`` sampled from it, and calls ``callback(state, metrics)``.

    ``optimizer``: Adam over actor and critic to continue (default: a fresh one, ``algo.search_lr``).
    With ``algo.search_lr_end`` set, the learning rate falls linearly from ``algo.search_lr`` to
    it over the phase (:func:`annealed_lr`), whose first frame is kept in ``state.extra`` so that a
    resumed run continues the schedule. Returns the last iteration's metrics.
    """
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers import RandomSampler
    from torchrl.objectives.value import GAE

    from paint_rl.learn.losses import cloning_parameters
    from paint_rl.train.collectors import build_collector

    a = cfg.algo
    target = state.frames + int(frames)
    metrics: dict[str, float] = {}
    if frames <= 0 or state.out_of_time():
        return metrics
    params = cloning_parameters(state.actor, state.critic)
    if optimizer is None:
        optimizer = torch.optim.Adam(params, lr=float(a.search_lr))
    gain_fn = make_gain_loss(state, cfg)
    loss_fn = SearchCloneLoss(
        state.actor,
        state.critic,
        kind=str(a.bc_kind),
        value_coef=float(a.value_coef),
        gain=gain_fn,
        cell_weight=float(a.get("search_cell_weight", 0.0)),
        cell_temperature=float(a.get("search_cell_temperature", 0.0)),
    )
    bc_weight = float(a.search_bc_weight)
    gae = GAE(gamma=float(a.gamma), lmbda=float(a.lmbda), value_network=state.critic)
    policy = make_search_policy(state, cfg, seed=int(cfg.seed) * 7919 + 101 + state.iteration)
    collector = build_collector(cfg, state.env, policy)
    keep = ["observation", "search_action", "value_target"]
    if gain_fn is not None:
        keep += ["canvas", "target", "position", "initial_loss"]
        if gain_fn.scale == "search":
            keep.append("search_gain")
    gen = torch.Generator().manual_seed(int(cfg.seed) * 31 + state.iteration)
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(int(a.search_buffer), device=cfg.device),
        sampler=RandomSampler(),
        batch_size=int(a.search_batch_size),
        generator=gen,
    )
    updates = int(a.search_updates)
    lr_end = a.search_lr_end
    # the schedule runs over the whole phase: a resumed run goes on from where it stopped
    start = int(state.extra.setdefault("search_start_frames", state.frames))
    begin, phase = (start, time.monotonic()), target - start
    try:
        t0 = time.perf_counter()
        for data in collector:
            if lr_end is not None:
                lr = annealed_lr(float(a.search_lr), float(lr_end), state, begin, phase)
                for group in optimizer.param_groups:
                    group["lr"] = lr
            t1 = time.perf_counter()
            state.frames += data.numel()
            with torch.no_grad():
                gae(data)
            flat = data.reshape(-1)
            buffer.extend(flat.select(*keep).to(cfg.device))
            state.actor.train()
            sums = {"bc": 0.0, "value": 0.0, "grad": 0.0, "gain": 0.0, "lose": 0.0, "cell": 0.0, "agree": 0.0}
            for _ in range(updates):
                batch = buffer.sample()
                out = loss_fn(batch)
                loss = bc_weight * out["loss_bc"] + out.get("loss_value", torch.zeros(()))
                if gain_fn is not None:  # computed by loss_fn from the same actor pass
                    loss = loss + out["loss_gain"]
                    sums["gain"] += float(out["loss_gain"].detach())
                    sums["lose"] += float(out["lose_share"])
                if loss_fn.cell_weight:  # computed by loss_fn from the same actor pass
                    loss = loss + out["loss_cell"]
                    sums["cell"] += float(out["loss_cell"].detach())
                    sums["agree"] += float(out["cell_agree"])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                sums["grad"] += float(torch.nn.utils.clip_grad_norm_(params, float(a.max_grad_norm)))
                optimizer.step()
                sums["bc"] += float(out["loss_bc"].detach())
                sums["value"] += float(out.get("loss_value", torch.zeros(())).detach())
            state.iteration += 1
            t2 = time.perf_counter()
            search_gain = flat.get("search_gain").mean()
            mean_gain = flat.get("mean_gain").mean()
            metrics = {
                "train/bc_loss": sums["bc"] / max(1, updates),
                "train/value_loss": sums["value"] / max(1, updates),
                "train/grad_norm": sums["grad"] / max(1, updates),
                "train/search_gain": 1e3 * float(search_gain),
                "train/mean_gain": 1e3 * float(mean_gain),
                "train/search_win": float((flat.get("search_gain") > flat.get("mean_gain")).float().mean()),
                "train/reward": float(flat.get(("next", "reward")).mean()),
                "train/value_target": float(flat.get("value_target").mean()),
                "time/collect": t1 - t0,
                "time/update": t2 - t1,
                "time/fps": data.numel() / max(t2 - t0, 1e-9),
                "train/lr": float(optimizer.param_groups[0]["lr"]),
            }
            if gain_fn is not None:
                metrics["train/gain_loss"] = sums["gain"] / max(1, updates)
                metrics["train/lose_share"] = sums["lose"] / max(1, updates)
            if loss_fn.cell_weight:
                metrics["train/cell_loss"] = sums["cell"] / max(1, updates)
                metrics["train/cell_agree"] = sums["agree"] / max(1, updates)
            if callback is not None:
                callback(state, metrics)
            log.debug(
                "search iteration %d: gain searched %.2f / mean %.2f (x1e-3), bc %.3f",
                state.iteration,
                metrics["train/search_gain"],
                metrics["train/mean_gain"],
                metrics["train/bc_loss"],
            )
            if state.frames >= target or state.out_of_time():
                break
            t0 = time.perf_counter()
    finally:
        collector.shutdown()
    return metrics
