"""The self-supervised steps of Table 2's schemes, trainer-agnostic (docs/design.md, section 4).

* :func:`ssl_round`: roll out (a random policy or the actor), relabel, clone and fit the value;
  one round on random rollouts is "SSL only", and the trainer's combined loop
  (:func:`paint_rl.train.schemes.run_ppo_ssl`) alternates rounds with PPO.
* :func:`bc_from_pairs` (expert data): cloning from a saved file of ``(o, a)`` pairs.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Literal

import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import EnvBase

from paint_rl.learn.losses import load_pairs, ssl_phase
from paint_rl.learn.relabel import GoalRelabel, flatten_relabelled
from paint_rl.learn.rollout import collect_trajectories

log = logging.getLogger(__name__)

__all__ = ["bc_from_pairs", "ssl_round"]


def ssl_round(
    env: EnvBase,
    actor: TensorDictModule,
    critic: TensorDictModule | None,
    *,
    policy: Literal["random", "actor"] | TensorDictModule = "random",
    n_episodes: int = 64,
    gamma: float = 0.99,
    relabel: GoalRelabel | None = None,
    generator: torch.Generator | None = None,
    **phase_kwargs: Any,
) -> dict[str, float]:
    """Roll out, relabel, then clone the actor and fit the critic on the relabelled samples.

    Args:
        env: the training env (``make_env``), whose observation transform the relabel copies.
        actor: the policy trained by cloning.
        critic: the value network regressed on ``q^`` (``None``: clone only).
        policy: who paints the rollouts: ``"random"`` (uniform actions), ``"actor"`` (``actor``,
            sampling) or another module.
        n_episodes: complete episodes to roll out.
        gamma: discount of the relabelled returns (ignored when ``relabel`` is given).
        relabel: the :class:`GoalRelabel` to use (default: ``GoalRelabel.from_env(env, gamma=gamma)``).
        generator: seeds the rollout's random policy/sampling and the batch order.
        **phase_kwargs: :func:`~paint_rl.learn.losses.ssl_phase` options (``epochs``, ``batch_size``,
            ``lr``, ``bc_kind``, ``optimizer``...).

    Returns:
        :func:`ssl_phase`'s metrics plus ``train/rollout_reward`` (the rollouts' mean cumulative
        reward on their real targets, in %), ``train/rollout_frames`` (steps of the collected
        episodes), ``train/relabel_kept`` and ``train/relabel_dropped``
        (trajectories).
    """
    generator = generator if generator is not None else torch.Generator().manual_seed(0)
    if isinstance(policy, str):
        if policy not in ("random", "actor"):
            raise ValueError(f"policy must be 'random', 'actor' or a module, got {policy!r}")
        painter = None if policy == "random" else actor
    else:
        painter = policy
    # Whole episodes, back to back ("cat"). The collector's buffers grow with its batch and with the
    # episodes asked of it, so both are kept small (measured: 1024 random episodes on 256 canvases
    # peaked at 11 GB in one piece, 3 GB like this); the observations are dropped (two thirds of a
    # step's bytes): the relabel recomputes them.
    width = int(env.batch_size.numel()) if env.batch_size else 1
    trajectories = collect_trajectories(
        env,
        painter,
        n_episodes,
        generator,
        frames_per_batch=4 * width,
        chunk=256,
        drop_keys=("observation", ("next", "observation")),
    )
    score = 100.0 * float(trajectories.get(("next", "reward")).sum()) / n_episodes

    relabel = relabel if relabel is not None else GoalRelabel.from_env(env, gamma=gamma)
    relabelled = relabel.relabel_flat(trajectories)
    samples = flatten_relabelled(relabelled, relabel)
    kept = int(relabelled.get(("next", "done")).sum())
    log.info(
        "ssl round: %d episodes (cumulative reward %.1f%%), %d kept, %d samples",
        n_episodes,
        score,
        kept,
        samples.shape[0],
    )
    metrics = ssl_phase(actor, critic, samples, generator=generator, **phase_kwargs)
    metrics.update(
        {
            "train/rollout_reward": score,
            "train/rollout_frames": float(trajectories.numel()),
            "train/relabel_kept": float(kept),
            "train/relabel_dropped": float(n_episodes - kept),
        }
    )
    return metrics


def bc_from_pairs(actor: TensorDictModule, path: str | Path, **phase_kwargs: Any) -> dict[str, float]:
    """Clone ``actor`` on the ``(observation, action)`` pairs saved at ``path`` (the expert path).

    Args:
        actor: the policy; its input must match the saved observations.
        path: a file of :func:`~paint_rl.learn.losses.save_pairs`.
        **phase_kwargs: :func:`~paint_rl.learn.losses.ssl_phase` options.
    """
    pairs = load_pairs(path)
    log.info("behaviour cloning on %d pairs from %s", pairs.shape[0], path)
    return ssl_phase(actor, None, pairs, **phase_kwargs)
