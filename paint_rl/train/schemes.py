"""The self-supervised schemes of Table 2 as training loops over the trainer's phases.

* ``ssl`` ("SSL only"): one round of roll out (random policy), relabel, clone + fit the value.
* ``ppo_ssl`` ("Combined", paper Algorithm 1 + Fig. 2): ``rounds`` x (roll out, relabel, clone + fit
  the value, PPO on the real targets); round 0 rolls out the random policy, later rounds the
  improved actor.
* ``search`` (search-improved cloning, :mod:`paint_rl.learn.search_bc`): optionally start from a
  checkpoint (``algo.init``) and run ``algo.ssl_first`` SSL rounds, then the search phase (the
  policy proposes, the exact renderer picks, the best is cloned) for the frame budget less
  ``algo.ppo_after``, then PPO for those frames.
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
from paint_rl.learn.models import grow_state, grown_part
from paint_rl.learn.spatial import spatial_state_from_gaussian
from paint_rl.learn.ssl import bc_from_pairs, ssl_round
from paint_rl.train.builders import build_env, model_signature
from paint_rl.train.checkpoint import (
    check_compatible,
    find_checkpoint,
    is_gaussian_into_prior,
    load_checkpoint,
)
from paint_rl.train.ppo import ppo_phase
from paint_rl.train.search import search_phase

if TYPE_CHECKING:
    from paint_rl.train.session import Run

log = logging.getLogger(__name__)

__all__ = ["run_bc", "run_ppo", "run_ppo_ssl", "run_search", "run_ssl"]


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


def validation_sets(r: Run):
    """Validation sets of both start kinds cut from the *training* images (``cfg.env.references``),
    never the benchmark images: for model selection (``algo.select_best``)."""
    from paint_rl.envs.benchmarks import make_validation_sets
    from paint_rl.envs.data import ImageSource

    source = ImageSource.training(str(r.cfg.env.references))
    n, seed, size = int(r.cfg.algo.val_n), int(r.cfg.algo.val_seed), int(r.cfg.env.canvas_size)
    return make_validation_sets(source, n, seed, patch_size=size)


def validate(r: Run, sets) -> float:
    """Mean score (%) of the deterministic actor on the validation sets; logged as ``val/*``."""
    from paint_rl.envs.benchmarks import evaluate_benchmarks
    from paint_rl.train.builders import env_stroke_kwargs

    e, env = r.cfg.eval, r.cfg.env
    scores = evaluate_benchmarks(
        r.state.actor,
        sets,
        max_steps=int(e.max_steps),
        t_min=int(e.t_min),
        report_steps=(),
        layout=env.layout,
        obs_size=int(env.obs_size),
        device=r.cfg.device,
        env_kwargs=env_stroke_kwargs(env),
    )
    mean = sum(scores[f"{b.name}/score"] for b in sets) / len(sets)
    r.log_metrics({**{f"val/{k}": v for k, v in scores.items()}, "val/score": mean})
    return mean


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
    sets = validation_sets(r) if a.select_best else None
    best: tuple[float, int, dict] | None = None
    for k in range(s.extra.get("ssl_rounds_done", 0), rounds):
        if k > 0 and s.out_of_time():
            log.info("wall-clock budget spent after %d ssl rounds", k)
            break
        _ssl_once(r, k, "random", optimizer)
        s.extra["ssl_rounds_done"] = k + 1
        if sets is not None:
            score = validate(r, sets)
            log.info("ssl round %d: validation score %.2f %% (training images)", k, score)
            if best is None or score > best[0]:
                nets = {"actor": s.actor.state_dict(), "critic": s.critic.state_dict()}
                best = (score, k, {n: {key: v.clone() for key, v in sd.items()} for n, sd in nets.items()})
        if (k + 1) % every == 0 or k + 1 == rounds or s.out_of_time():
            r.evaluate()
        r.save()
    if best is not None:
        s.actor.load_state_dict(best[2]["actor"])
        s.critic.load_state_dict(best[2]["critic"])
        s.extra["ssl_best_round"] = best[1]
        r.log_metrics({"val/best_round": float(best[1]), "val/best_score": best[0]})
        log.info("ssl: kept round %d (validation score %.2f %%)", best[1], best[0])
        r.evaluate()  # the run's final scores are the kept round's
        r.save()


def run_ppo_ssl(r: Run) -> None:
    """Combined: ``algo.rounds`` x (roll out, relabel, clone + value, PPO on the real targets).

    PPO's frame budget (what is left of ``algo.total_frames`` after round 0's rollouts) is split
    evenly over the rounds, in whole collector batches; the wall-clock budget cuts the loop short.
    """
    a, s = r.cfg.algo, r.state
    rounds = _begin_rounds(r)
    fpb = int(r.cfg.collector.frames_per_batch)
    deadline = s.deadline
    for k in range(rounds):
        if s.out_of_time():
            log.info("wall-clock budget spent before round %d", k)
            break
        # With a wall-clock budget each round gets an even share of the time left (rollouts,
        # cloning and PPO together), so that a short budget still runs every round.
        if deadline is not None and a.round_minutes:
            s.deadline = min(deadline, time.monotonic() + (deadline - time.monotonic()) / (rounds - k))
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
        s.deadline = deadline
        scores = r.evaluate()
        r.log_metrics({"round/index": float(k), "round/frames": float(s.frames)})
        log.info(
            "ppo_ssl round %d/%d done at %d frames: benchmark 1 %.2f %%, benchmark 2 %.2f %%",
            k + 1,
            rounds,
            s.frames,
            scores["eval/benchmark1/score"],
            scores["eval/benchmark2/score"],
        )
        r.save()
    s.deadline = deadline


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


def load_init(r: Run, where: str) -> None:
    """Load the actor and critic weights of the checkpoint ``where`` into the run (a warm start).

    A checkpoint without the trunk's fine branch (``model.fine_channels``) warm-starts a config with
    one: the branch starts at zero, so the run begins from exactly the checkpoint's policy. A Gaussian
    actor's checkpoint warm-starts ``model.name=spatial model.prior=true``: its trunk and head become
    the mixture's trunk and base, the spatial head starts at zero, so the run begins from the
    checkpoint's deterministic policy.
    """
    path = find_checkpoint(where)
    data = load_checkpoint(path)
    signature = model_signature(r.cfg)
    check_compatible(data, signature, path, grow=True)
    if is_gaussian_into_prior(data.get("signature", {}).get("model", {}), signature["model"]):
        r.state.actor.load_state_dict(spatial_state_from_gaussian(r.state.actor, data["actor"]))
        r.state.critic.load_state_dict(data["critic"])
        log.info("initialised the spatial actor's trunk and Gaussian head, and the critic, from %s", path)
        return
    kept = grow_state(r.state.actor, data["actor"]) + grow_state(r.state.critic, data["critic"])
    log.info("initialised actor and critic from %s", path)
    if kept:
        parts = sorted({grown_part(k) for k in kept})
        log.info(
            "%s: not in the checkpoint, started with a zero output (%d tensors)",
            " and ".join(parts),
            len(kept),
        )


def run_search(r: Run) -> None:
    """Search-improved cloning: [init] -> ``algo.ssl_first`` SSL rounds -> search phase -> [PPO].

    The search phase (:func:`paint_rl.train.search.search_phase`) runs until ``algo.total_frames -
    algo.ppo_after`` frames (or the wall-clock budget), PPO for the rest. A resumed run skips the
    completed SSL rounds and continues the search phase to the same frame count (with a fresh Adam).
    """
    a, s = r.cfg.algo, r.state
    if a.init and s.frames == 0 and not s.extra.get("init_done"):
        load_init(r, str(a.init))
        s.extra["init_done"] = True
    if r.cfg.eval.at_start and s.frames == 0:
        r.evaluate()
    for k in range(s.extra.get("ssl_rounds_done", 0), int(a.ssl_first)):
        if k > 0 and s.out_of_time():
            break
        _ssl_once(r, k, "random")
        s.extra["ssl_rounds_done"] = k + 1
        r.evaluate()
        r.save()
    search_until = max(0, int(a.total_frames) - int(a.ppo_after))
    if s.frames < search_until and not s.out_of_time():
        search_phase(s, r.cfg, search_until - s.frames, callback=r.on_iteration)
        r.save()
    if int(a.ppo_after) > 0 and r.remaining_frames() > 0:
        ppo_phase(s, r.cfg, r.remaining_frames(), callback=r.on_iteration)
