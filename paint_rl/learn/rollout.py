"""Collect whole painting trajectories for relabelling: of a random policy or of a given actor."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from paint_rl.envs.policies import UniformPolicy

log = logging.getLogger(__name__)

__all__ = ["collect_trajectories"]


def collect_trajectories(
    env: EnvBase,
    policy: TensorDictModuleBase | None,
    n_episodes: int,
    generator: torch.Generator | None = None,
    *,
    exploration: ExplorationType = ExplorationType.RANDOM,
    frames_per_batch: int | None = None,
    traj_format: Literal["cat", "padded"] = "cat",
    chunk: int | None = None,
    drop_keys: Sequence[NestedKey] = (),
) -> TensorDictBase:
    """``n_episodes`` complete episodes of ``policy`` on ``env``, in a layout GoalRelabel reads.

    Uses TorchRL's :class:`~torchrl.collectors.Collector` with ``trajs_per_batch=n_episodes``.
    ``traj_format="cat"`` (default): ``(sum T_i,)``, the whole episodes (reset to done) back to
    back. ``"padded"``: ``(n_episodes, Tmax)``, one episode per row, zero-padded along time, with
    the valid steps in ``("collector", "mask")``; with image observations and episodes of very
    different lengths (the critic condition) padding costs a lot of memory (1024 episodes padded to
    50 steps did not fit in 23 GB).

    Args:
        env: a batched painting env with its observation transform (``make_env``).
        policy: an actor, or ``None`` for :class:`UniformPolicy` actions.
        n_episodes: episodes to collect.
        generator: seeds the random policy, and the actor's sampling (through a private RNG state:
            the global one is left as it was).
        exploration: how the actor acts (``RANDOM``: it samples, as PPO's rollouts do).
        frames_per_batch: the collector's polling granularity (default: one full-length episode
            per env, ``B * max_steps``). Frames of episodes still running when the ``n_episodes``-th
            one ends are thrown away, so short episodes (critic condition) waste less with a
            smaller value.

        chunk: collect at most this many episodes per collector (``"cat"`` only). TorchRL's
            trajectory collector holds ``n_episodes * max_steps`` frames of buffers whatever the
            episodes' real lengths (4 GB for 1024 episodes of 50 steps without observations), so
            large collections go chunk by chunk.
        drop_keys: entries removed from each chunk before the chunks are joined (e.g. the
            observations, which the relabel recomputes).

    Returns:
        A ``(sum T_i,)`` or ``(n_episodes, Tmax)`` tensordict.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if chunk is not None and chunk < n_episodes:
        if traj_format != "cat":
            raise ValueError("chunked collection needs traj_format='cat'")
        generator = generator if generator is not None else torch.Generator().manual_seed(0)
        if policy is None:  # one random policy (one stream) for every chunk
            policy = UniformPolicy(env.action_spec.shape[-1], generator)
        parts, left = [], n_episodes
        while left > 0:
            part = collect_trajectories(
                env,
                policy,
                min(chunk, left),
                generator,
                exploration=exploration,
                frames_per_batch=frames_per_batch,
                drop_keys=drop_keys,
            )
            parts.append(part)
            left -= min(chunk, left)
        return torch.cat(parts, 0)
    generator = generator if generator is not None else torch.Generator().manual_seed(0)
    if policy is None:
        policy = UniformPolicy(env.action_spec.shape[-1], generator)
    width = int(env.batch_size.numel()) if env.batch_size else 1
    max_steps = getattr(env, "max_steps", None) or getattr(getattr(env, "base_env", None), "max_steps", 50)
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch or width * max_steps,
        total_frames=-1,
        trajs_per_batch=n_episodes,
        traj_format=traj_format,
        exploration_type=exploration,
        auto_register_policy_transforms=False,
    )
    seed = int(torch.randint(2**62, (1,), generator=generator, device=generator.device))
    device = torch.device(env.device) if env.device is not None else torch.device("cpu")
    forked = [device] if device.type == "cuda" else []
    try:
        with torch.random.fork_rng(devices=forked), set_exploration_type(exploration), torch.no_grad():
            torch.manual_seed(seed)
            batch = next(iter(collector))
    finally:
        collector.shutdown()
    log.debug("collected %d episodes (%s), batch %s", n_episodes, traj_format, tuple(batch.shape))
    return batch.exclude(*drop_keys) if drop_keys else batch
