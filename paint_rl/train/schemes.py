"""The self-supervised schemes of Table 2 as training loops over the trainer's phases.

* ``ssl`` ("SSL only"): one round of roll out (random policy), relabel, clone + fit the value.
* ``ppo_ssl`` ("Combined", paper Algorithm 1 + Fig. 2): ``rounds`` x (roll out, relabel, clone + fit
  the value, PPO on the real targets); round 0 rolls out the random policy, later rounds the
  improved actor.
* ``bc`` (expert data): clone from a saved file of ``(observation, action)`` pairs
  (:func:`paint_rl.learn.losses.save_pairs`, :func:`paint_rl.envs.greedy.write_expert_dataset`), then PPO for
  whatever frame budget is left (none by default).

Every scheme shares :class:`~paint_rl.train.run.Run`'s plumbing: evaluations, checkpoints after each
phase, the wall-clock budget (``algo.max_minutes``) and resume (completed rounds are skipped).
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING

import torch
from omegaconf import OmegaConf

from paint_rl.learn.losses import cloning_parameters
from paint_rl.learn.ssl import bc_from_pairs, ssl_round
from paint_rl.train.builders import build_env
from paint_rl.train.ppo import ppo_phase

if TYPE_CHECKING:
    from paint_rl.train.session import Run

log = logging.getLogger(__name__)

__all__ = ["run_bc", "run_ppo", "run_ppo_ssl", "run_ssl"]


def _rollout_env(r: Run, k: int):
    """The env the self-supervised rollouts run on: the training env with the ``algo.ssl_*`` episode rules."""
    a = r.cfg.algo
    rules = {
        "max_steps": int(a.ssl_max_steps),
        "critic_condition": bool(a.ssl_critic_condition),
        "num_envs": int(a.ssl_num_envs),
    }
    cfg = OmegaConf.merge(r.cfg, {"env": rules})
    return build_env(cfg, seed=int(r.cfg.seed) * 1000 + 17 + k)


def _ssl_once(
    r: Run, k: int, policy: str, optimizer: torch.optim.Optimizer | None = None
) -> dict[str, float]:
    """Round ``k``'s rollout + relabel + clone/value phase on the run's actor and critic.

    ``optimizer``: the cloning optimizer to continue (default: a fresh Adam with ``algo.ssl_lr``).
    """
    a, s = r.cfg.algo, r.state
    t0 = time.perf_counter()
    generator = torch.Generator().manual_seed(int(r.cfg.seed) * 7919 + k)
    env = _rollout_env(r, k)
    try:
        metrics = ssl_round(
            env,
            s.actor,
            s.critic,
            policy=policy,
            n_episodes=int(a.ssl_episodes),
            gamma=float(a.gamma),
            generator=generator,
            epochs=int(a.ssl_epochs),
            batch_size=int(a.ssl_batch_size),
            lr=float(a.ssl_lr),
            bc_kind=str(a.bc_kind),
            value_coef=float(a.value_coef),
            optimizer=optimizer,
        )
    finally:
        env.close()
    s.frames += int(metrics.get("train/rollout_frames", 0))
    metrics["time/ssl_round"] = time.perf_counter() - t0
    metrics["ssl/round"] = float(k)
    r.log_metrics(metrics)
    log.info(
        "ssl round %d (%s rollouts): bc %.3f, value %.4f, %d samples, %.1f s",
        k,
        policy,
        metrics.get("train/bc_loss", float("nan")),
        metrics.get("train/value_loss", float("nan")),
        int(metrics.get("train/ssl_samples", 0)),
        metrics["time/ssl_round"],
    )
    return metrics


def _begin_rounds(r: Run) -> int:
    """``algo.rounds`` (validated), after the untrained policy's evaluation on a fresh run."""
    rounds = int(r.cfg.algo.rounds)
    if rounds < 1:
        raise ValueError(f"algo.rounds must be >= 1, got {rounds}")
    if r.cfg.eval.at_start and r.state.frames == 0:
        r.evaluate()
    return rounds


def run_ssl(r: Run) -> None:
    """SSL only: cloning on relabelled rollouts of the random policy, ``algo.rounds`` batches of them.

    Each round rolls out ``algo.ssl_episodes`` fresh random-policy episodes, relabels them and
    clones the actor (and fits the critic) on them; the actor carries over from round to round,
    so the rounds together are one cloning run on ``rounds x ssl_episodes`` random episodes (the
    paper's "SSL only" row is ``rounds=1``). The wall-clock budget (``algo.max_minutes``) ends
    the loop early after at least one round, so that SSL only can be given the same budget as
    the other schemes.
    """
    a, s = r.cfg.algo, r.state
    rounds = _begin_rounds(r)
    every = max(1, int(a.eval_every_rounds))
    # One Adam for all rounds (the rounds are one cloning run on a stream of fresh data); a
    # resumed run starts a new one.
    optimizer = torch.optim.Adam(cloning_parameters(s.actor, s.critic), lr=float(a.ssl_lr))
    for k in range(s.extra.get("ssl_rounds_done", 0), rounds):
        if k > 0 and s.out_of_time():
            log.info("wall-clock budget spent after %d ssl rounds", k)
            break
        _ssl_once(r, k, "random", optimizer)
        s.extra["ssl_rounds_done"] = k + 1
        if (k + 1) % every == 0 or k + 1 == rounds or s.out_of_time():
            r.evaluate()
        r.save()


def run_ppo_ssl(r: Run) -> None:
    """Combined: ``algo.rounds`` x (roll out, relabel, clone + value, PPO on the real targets).

    PPO's frame budget (what is left of ``algo.total_frames`` after round 0's rollouts) is split
    evenly over the rounds, in whole collector batches; the wall-clock budget cuts the loop short.
    """
    a, s = r.cfg.algo, r.state
    rounds = _begin_rounds(r)
    fpb = int(r.cfg.collector.frames_per_batch)
    for k in range(rounds):
        if s.out_of_time():
            log.info("wall-clock budget spent before round %d", k)
            break
        if s.extra.get("ssl_rounds_done", 0) <= k:
            _ssl_once(r, k, "random" if k == 0 and a.first_policy == "random" else "actor")
            s.extra["ssl_rounds_done"] = k + 1
            # PPO of this round runs until this frame count (fixed once, so resume ends on it).
            left = max(0, int(a.total_frames) - s.frames)
            per_round = math.ceil(left / (rounds - k) / fpb) * fpb
            s.extra["round_target"] = s.frames + per_round
            r.evaluate()
            r.save()
        frames = int(s.extra.get("round_target", s.frames)) - s.frames
        if frames > 0:
            ppo_phase(s, r.cfg, frames, callback=r.on_iteration)
        r.save()


def run_bc(r: Run) -> None:
    """Expert data: clone the actor on ``algo.pairs``, then PPO for ``algo.total_frames`` (0: none)."""
    a, s = r.cfg.algo, r.state
    if not a.pairs:
        raise ValueError("algo=bc needs algo.pairs=<file of (observation, action) pairs> (see docs/ssl.md)")
    if r.cfg.eval.at_start and s.frames == 0 and not s.extra.get("bc_done"):
        r.evaluate()
    if not s.extra.get("bc_done"):
        metrics = bc_from_pairs(
            s.actor,
            a.pairs,
            epochs=int(a.ssl_epochs),
            batch_size=int(a.ssl_batch_size),
            lr=float(a.ssl_lr),
            bc_kind=str(a.bc_kind),
            generator=torch.Generator().manual_seed(int(r.cfg.seed)),
        )
        r.log_metrics(metrics)
        s.extra["bc_done"] = True
        r.evaluate()
        r.save()
    if r.remaining_frames() > 0:
        ppo_phase(s, r.cfg, r.remaining_frames(), callback=r.on_iteration)


def run_ppo(r: Run) -> None:
    """RL only: PPO from scratch until the frame budget (or the wall-clock budget) is spent."""
    if r.cfg.eval.at_start and r.state.frames == 0:
        r.evaluate()
    ppo_phase(r.state, r.cfg, r.remaining_frames(), callback=r.on_iteration)
