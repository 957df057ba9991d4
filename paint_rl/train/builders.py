"""Build the parts of a training run from its config: env, models, collector, logger, benchmarks."""

from __future__ import annotations

import logging
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import TransformedEnv

from paint_rl.envs.benchmarks import Benchmark, make_benchmark
from paint_rl.envs.observation import observation_shape
from paint_rl.envs.painting_env import make_env
from paint_rl.learn.models import make_models

log = logging.getLogger(__name__)

__all__ = [
    "build_benchmarks",
    "build_env",
    "build_logger",
    "build_models",
    "check_device",
    "env_stroke_kwargs",
    "model_signature",
    "obs_shape_of",
]


def _plain(cfg: Any) -> dict:
    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)


def env_stroke_kwargs(env_cfg: Any) -> dict:
    """Stroke parameters that every env of a run (training and benchmarks) shares."""
    env_cfg = _plain(env_cfg)
    kwargs = {
        "width_range": tuple(env_cfg["width_range"]),
        "alpha": float(env_cfg["alpha"]),
        "brush": env_cfg["brush"],
    }
    if env_cfg.get("max_move") is not None:
        kwargs["max_move"] = float(env_cfg["max_move"])
    return kwargs


def check_device(device: str | torch.device) -> torch.device:
    """``device`` as a ``torch.device``; a CUDA device on a machine without one raises ``ValueError``."""
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"device={device!r} was asked for but torch.cuda.is_available() is False "
            f"(torch {torch.__version__}): use device=cpu, or install a CUDA build of torch on a GPU machine"
        )
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"device={device!r}: only {torch.cuda.device_count()} CUDA device(s) here")
    return dev


def build_env(cfg: Any, *, seed: int | None = None, device: str | None = None) -> TransformedEnv:
    """The training env of ``cfg.env``: :func:`~paint_rl.envs.painting_env.make_env` of its fields.

    The schema's fields (:class:`~paint_rl.train.config.EnvConfig`) are named like ``make_env``'s
    parameters; ``name`` picks the env family and ``num_envs`` is the batch size.
    """
    e = _plain(cfg.env)
    e.pop("name", None)
    num_envs = e.pop("num_envs")
    e["width_range"] = tuple(e["width_range"])
    device = str(check_device(device or cfg.device))
    return make_env(num_envs, device=device, seed=int(cfg.seed if seed is None else seed), **e)


def obs_shape_of(cfg: Any) -> tuple[int, int, int]:
    """Observation shape ``(C, H, W)`` implied by ``cfg.env`` (without building an env)."""
    return tuple(observation_shape(cfg.env.layout, int(cfg.env.obs_size)))


def model_signature(cfg: Any) -> dict:
    """What a checkpoint's weights depend on: the observation shape and the network's shape.

    Only :data:`WEIGHT_KEYS` of ``cfg.model`` count: options that do not change the parameters
    (``min_scale``, or keys that a config of another version holds) do not make a checkpoint
    incompatible.
    """
    model = {**WEIGHT_DEFAULTS, **{k: v for k, v in _plain(cfg.model).items() if k in WEIGHT_KEYS}}
    return {"obs_shape": list(obs_shape_of(cfg)), "model": model}


#: ``model.name`` values: the paper's Gaussian actor, or the spatial mixture actor
#: (:mod:`paint_rl.learn.spatial`); the critic is the paper's in both.
MODEL_NAMES = ("cnn", "spatial")

#: The ``cfg.model`` keys that shape the networks' parameters (:func:`model_signature`).
WEIGHT_KEYS = (
    "name",
    "channels",
    "hidden",
    "shared_trunk",
    "fine_channels",
    "prior",
    "mix_kernel",
    "mix_channels",
    "pick",
)

#: The value a checkpoint means when its signature lacks a key (it was saved before the key existed).
WEIGHT_DEFAULTS = {"fine_channels": 0, "prior": False, "mix_kernel": 3, "mix_channels": 0, "pick": 0}


def build_models(cfg: Any):
    """``(actor, critic)`` for ``cfg.model`` and the observation shape of ``cfg.env``."""
    m = cfg.model
    check_device(cfg.device)
    if m.name not in MODEL_NAMES:
        raise ValueError(f"unknown model.name {m.name!r} (known: {', '.join(map(repr, MODEL_NAMES))})")
    kwargs = {}
    build = make_models
    if m.name == "spatial":
        from paint_rl.learn.spatial import make_spatial_models as build
    if int(m.get("fine_channels", 0)):
        if m.name != "cnn":
            raise ValueError(
                f"model.fine_channels is a branch of the cnn trunk; model.name={m.name} has none"
            )
        kwargs["fine"] = int(m.fine_channels)
    if bool(m.get("prior", False)):
        if m.name != "spatial":
            raise ValueError(
                f"model.prior builds the spatial mixture around a Gaussian head; model.name={m.name} has none"
            )
        kwargs["prior"] = True
    branch = ("mix_kernel", "mix_channels")
    mix = {k: int(m.get(k, WEIGHT_DEFAULTS[k])) for k in branch}
    if mix != {k: WEIGHT_DEFAULTS[k] for k in branch}:
        if m.name != "spatial":
            raise ValueError(
                f"model.mix_kernel and model.mix_channels shape the spatial actor's branch; "
                f"model.name={m.name} has none"
            )
        kwargs.update(mix)
    if int(m.get("pick", 0)):
        if m.name != "spatial":
            raise ValueError(
                f"model.pick chooses among the spatial mixture's cells; model.name={m.name} has none"
            )
        kwargs["pick"] = int(m.pick)
    actor, critic = build(
        obs_shape_of(cfg),
        channels=int(m.channels),
        hidden=int(m.hidden),
        shared_trunk=bool(m.shared_trunk),
        min_scale=float(m.get("min_scale", 1e-3)),
        **kwargs,
    )
    return actor.to(cfg.device), critic.to(cfg.device)


#: ``logger.name`` -> (TorchRL's logger type, experiment name, the package it needs and how to get it)
LOGGERS = {
    "csv": ("csv", "logs", None),
    "tensorboard": ("tensorboard", "tensorboard", ("tensorboard", "pip install 'paint_rl[tensorboard]'")),
    "wandb": ("wandb", None, ("wandb", "pip install wandb")),
}


def build_logger(cfg: Any, out_dir: str):
    """A TorchRL logger (``get_logger``: CSV, TensorBoard, W&B) writing under ``out_dir``, or ``None``."""
    from torchrl.record.loggers import get_logger

    name = cfg.logger.name
    if name == "none":
        return None
    if name not in LOGGERS:
        raise ValueError(f"unknown logger.name {name!r} (known: {', '.join(LOGGERS)}, none)")
    kind, exp_name, needs = LOGGERS[name]
    if needs is not None:
        _require(needs[0], f"logger={name}", needs[1])
    kwargs = {"wandb_kwargs": {"project": cfg.logger.project}} if kind == "wandb" else {}
    return get_logger(kind, out_dir, exp_name or str(cfg.algo.name), **kwargs)


def _require(module: str, what: str, how: str) -> None:
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise ValueError(f"{what} needs the {module!r} package, which is not installed ({how})")


def build_benchmarks(cfg: Any) -> list[Benchmark]:
    """The two fixed benchmark sets evaluated during training (``cfg.eval``)."""
    from paint_rl.envs.data import ImageSource

    size = int(cfg.env.canvas_size)
    source = ImageSource.from_spec(cfg.eval.images) if cfg.eval.images else None
    return [make_benchmark(k, int(cfg.eval.n), int(cfg.eval.seed), source, patch_size=size) for k in (1, 2)]
