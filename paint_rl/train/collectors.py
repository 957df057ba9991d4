"""The training collectors: :func:`build_collector` picks TorchRL's single-process, multi-process or Ray one.

The worker processes (or Ray actors) build their own copies of the training env from a picklable
:class:`EnvMaker`, each with its own seed, and run the policy whose weights the trainer pushes to
them before every batch. ``collector.frames_per_batch`` is the total of one iteration, over all
workers; each worker collects an equal share, so that share must be a multiple of ``env.num_envs``
(every worker paints ``env.num_envs`` canvases).

Ray is an optional dependency (``pip install .[ray]``); it is imported only when ``collector=ray``.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, TransformedEnv
from torchrl.weight_update import SharedMemWeightSyncScheme

from paint_rl.envs.transforms import PaintObservation
from paint_rl.train.builders import build_env

log = logging.getLogger(__name__)

#: total_frames given to the Ray collector: more than any run collects (the trainer stops itself).
RAY_UNBOUNDED = 2**62

__all__ = [
    "EnvMaker",
    "build_collector",
    "build_multiprocess_collector",
    "build_ray_collector",
    "worker_seed",
]


def worker_seed(seed: int, worker: int) -> int:
    """A seed for ``worker`` that no other (run seed, worker) pair shares."""
    return int(np.random.SeedSequence([int(seed), int(worker)]).generate_state(1)[0])


class EnvMaker:
    """A picklable constructor of the training env, for collector workers in other processes.

    Args:
        env_cfg: the run's ``env`` config (plain containers).
        seed: seed of this worker's env.
        device: torch device of the env.
        extra: transforms appended after the observation transform (cloned from the trainer's env,
            for example the ``RewardSum`` that gives episode returns).
    """

    def __init__(self, env_cfg: dict, seed: int, device: str, extra: list | None = None):
        self.env_cfg = env_cfg
        self.seed = int(seed)
        self.device = str(device)
        self.extra = list(extra or [])

    def __call__(self) -> TransformedEnv:
        cfg = OmegaConf.create({"env": self.env_cfg, "seed": self.seed, "device": self.device})
        env = build_env(cfg)
        for transform in self.extra:
            env.append_transform(transform.clone())
        return env


def _env_makers(cfg: Any, env: TransformedEnv, workers: int) -> list[EnvMaker]:
    env_cfg = (
        OmegaConf.to_container(cfg.env, resolve=True) if isinstance(cfg.env, DictConfig) else dict(cfg.env)
    )
    # Everything the trainer added after build_env's observation transform goes to the workers too.
    transforms = env.transform if isinstance(env.transform, Compose) else [env.transform]
    extra = [t.clone() for t in transforms if not isinstance(t, PaintObservation)]
    return [EnvMaker(env_cfg, worker_seed(cfg.seed, i), str(cfg.device), extra) for i in range(workers)]


def _worker_batch(cfg: Any, env: TransformedEnv, workers: int) -> int:
    """Frames per worker and batch; raises naming the numbers when they do not divide."""
    fpb, b = int(cfg.collector.frames_per_batch), int(env.batch_size[0])
    if workers < 1:
        raise ValueError(f"collector.num_workers must be at least 1, got {workers}")
    if fpb % (workers * b):
        raise ValueError(
            f"collector.frames_per_batch ({fpb}) must be a multiple of collector.num_workers x env.num_envs "
            f"({workers} x {b} = {workers * b}): each worker collects an equal share of whole env steps"
        )
    return fpb // workers


def build_multiprocess_collector(cfg: Any, env: TransformedEnv, policy) -> MultiSyncCollector:
    """``collector.num_workers`` processes, each stepping its own env; one batch gathers all of them.

    The weights are copied to the workers before each batch (``update_at_each_batch``), so every
    batch is collected with the policy of the latest PPO update, as with the single collector.
    """
    workers = int(cfg.collector.num_workers)
    _worker_batch(cfg, env, workers)
    log.info("multiprocess collector: %d workers", workers)
    return MultiSyncCollector(
        _env_makers(cfg, env, workers),
        policy,
        frames_per_batch=int(cfg.collector.frames_per_batch),
        total_frames=-1,
        device=cfg.device,
        update_at_each_batch=True,
        # Workers keep their own copy of the weights, so a batch never mixes two weight versions.
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
        cat_results=0,  # (workers x num_envs, T), the single collector's layout
        auto_register_policy_transforms=False,
    )


class _Gathered:
    """Ray's gathered batch, ``(workers, num_envs, T)`` without a device, as the single collector's
    ``(workers x num_envs, T)`` on the trainer's device (the PPO update's buffer needs a device)."""

    def __init__(self, device: str):
        self.device = device

    def __call__(self, data):
        return data.to(self.device).reshape(-1, data.shape[-1])


def ray_init_config(c: Any) -> dict:
    """``ray.init`` arguments: connect to ``collector.address``, or start a local instance."""
    if c.address:
        return {"address": str(c.address)}
    config: dict[str, Any] = {"address": None, "include_dashboard": False}
    if c.num_cpus is not None:
        config["num_cpus"] = int(c.num_cpus)
    return config


def build_ray_collector(cfg: Any, env: TransformedEnv, policy):
    """``collector.num_workers`` Ray actors, each running a TorchRL collector on its own env.

    Connects to the Ray cluster at ``collector.address`` (``"auto"`` or ``"ray://host:10001"``)
    or, with ``address: null``, starts a local Ray instance with ``collector.num_cpus`` CPUs that is
    shut down with the collector. A Ray session already initialised in this process is reused.
    """
    try:
        from torchrl.collectors.distributed import RayCollector
    except ImportError as exc:  # pragma: no cover - torchrl always ships the module
        raise ImportError("collector=ray needs torchrl's distributed collectors") from exc
    try:
        import ray  # noqa: F401
    except ImportError as exc:
        raise ImportError(
            "collector=ray needs Ray: pip install 'paint_rl[ray]' (or pip install ray)"
        ) from exc
    c = cfg.collector
    workers = int(c.num_workers)
    _worker_batch(cfg, env, workers)
    remote = {"num_cpus": float(c.cpus_per_worker)}
    if float(c.gpus_per_worker) > 0:
        remote["num_gpus"] = float(c.gpus_per_worker)
    log.info("ray collector: %d workers, address %s", workers, c.address or "local")
    collector = RayCollector(
        _env_makers(cfg, env, workers),
        policy,
        frames_per_batch=int(c.frames_per_batch),
        # torchrl 0.15's RayCollector yields nothing for total_frames=-1 (it compares the frames it
        # has collected with -1): ask for "never stop" with a count no run reaches.
        total_frames=RAY_UNBOUNDED,
        device=cfg.device,
        collector_class=Collector,
        collector_kwargs={"auto_register_policy_transforms": False},
        num_collectors=workers,
        sync=True,
        update_after_each_batch=True,  # push the latest weights before every batch
        ray_init_config=ray_init_config(c),
        remote_configs=remote,
        postproc=_Gathered(str(cfg.device)),
    )
    collector.update_policy_weights_(policy)  # the workers start from the trainer's weights
    return collector


def build_collector(cfg: Any, env: TransformedEnv, policy):
    """A collector of ``cfg.collector.frames_per_batch`` frames per iteration, unbounded in total.

    ``collector.name`` picks the backend: ``single`` (``torchrl.collectors.Collector`` on ``env`` in
    this process; ``sync`` is its old name), ``multiprocess`` (``MultiSyncCollector``) or ``ray``
    (``RayCollector``); the last two build their own envs like ``env`` in their workers (see
    below). The caller stops iterating when its frame budget is reached,
    so that a resumed run ends on exactly the same frame count as an uninterrupted one.
    """
    c = cfg.collector
    if c.name == "multiprocess":
        return build_multiprocess_collector(cfg, env, policy)
    if c.name == "ray":
        return build_ray_collector(cfg, env, policy)
    if c.name not in ("single", "sync"):
        raise ValueError(f"unknown collector.name {c.name!r} (known: 'single', 'multiprocess', 'ray')")
    fpb = int(c.frames_per_batch)
    b = int(env.batch_size[0])
    if fpb % b:
        raise ValueError(f"collector.frames_per_batch ({fpb}) must be a multiple of env.num_envs ({b})")
    return Collector(
        env,
        policy,
        frames_per_batch=fpb,
        total_frames=-1,
        device=cfg.device,
        auto_register_policy_transforms=False,
    )
