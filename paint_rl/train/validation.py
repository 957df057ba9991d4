"""``validate(cfg)``: every value of a training config checked before anything is built.

:func:`paint_rl.train.run.run` calls :func:`validate` first, so a bad value fails with one
``ValueError`` naming the key (``algo.epochs must be >= 1, got 0``) before the run folder, the env,
the networks or the logger exist. The schemas (:mod:`paint_rl.train.config`) already refuse
misspelt keys and wrong types; this module adds

* keys added with ``+`` that no schema declares (``+algo.lerning_rate=1``);
* ranges (``algo.gamma`` in [0, 1], ``algo.minibatch_size >= 1``, ``seed >= 0``, ...);
* relations between keys (``algo.minibatch_size <= collector.frames_per_batch``,
  ``collector.frames_per_batch`` a multiple of ``collector.num_workers x env.num_envs``);
* files that must exist (``resume``, ``algo.pairs``, ``env.references``, ``eval.images``).

A key that a config does not hold is not checked, so a new scheme's schema needs no entry here
unless it adds keys with ranges of its own.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

__all__ = ["validate", "unknown_keys"]


def _num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _at_least(lo: float) -> tuple[Callable[[Any], bool], str]:
    return (lambda x: _num(x) and x >= lo), f">= {lo}"


def _above(lo: float) -> tuple[Callable[[Any], bool], str]:
    return (lambda x: _num(x) and x > lo), f"> {lo}"


def _within(lo: float, hi: float) -> tuple[Callable[[Any], bool], str]:
    return (lambda x: _num(x) and lo <= x <= hi), f"in [{lo}, {hi}]"


def _one_of(*names: str) -> tuple[Callable[[Any], bool], str]:
    return (lambda x: x in names), "one of " + ", ".join(repr(n) for n in names)


def _odd_at_least(lo: int) -> tuple[Callable[[Any], bool], str]:
    return (lambda x: isinstance(x, int) and not isinstance(x, bool) and x >= lo and x % 2 == 1), (
        f"an odd integer >= {lo}"
    )


def _optional(check: tuple[Callable[[Any], bool], str]) -> tuple[Callable[[Any], bool], str]:
    ok, text = check
    return (lambda x: x is None or ok(x)), f"null or {text}"


#: The smallest training canvas: smaller ones leave the strokes no room (Benchmark 1 scored
#: -218 % at ``env.canvas_size=3``).
MIN_CANVAS = 16
#: The CNN trunk's 8-4-3 convolutions need observations of at least this side.
MIN_OBS = 36

#: ``dotted key -> (predicate, what the key must be)``; keys a config lacks are skipped.
RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "seed": _within(0, 2**32 - 1),
    "threads": _optional(_at_least(1)),
    "checkpoint_every": _at_least(0),
    "env.num_envs": _at_least(1),
    "env.layout": _one_of("stacked", "tiled"),
    "env.obs_size": _at_least(MIN_OBS),
    "env.canvas_size": _at_least(MIN_CANVAS),
    "env.max_move": _optional(_above(0)),
    "env.alpha": (lambda x: _num(x) and 0 < x <= 1, "in (0, 1]"),
    "env.max_steps": _at_least(1),
    "env.t_min": _at_least(0),
    "env.start": _one_of("blank", "image"),
    "env.n_patches": _at_least(1),
    "model.name": _one_of("cnn", "spatial"),  # paint_rl.train.builders.MODEL_NAMES
    "model.channels": _at_least(1),
    "model.hidden": _at_least(1),
    "model.min_scale": _above(0),
    "model.fine_channels": _at_least(0),
    "model.mix_kernel": _odd_at_least(1),
    "model.mix_channels": _at_least(0),
    "model.pick": _at_least(0),
    "algo.total_frames": _at_least(0),
    "algo.max_minutes": _optional(_at_least(0)),
    "algo.lr": _above(0),
    "algo.lr_end_factor": _within(0, 1),
    "algo.gamma": _within(0, 1),
    "algo.lmbda": _within(0, 1),
    "algo.epochs": _at_least(1),
    "algo.minibatch_size": _at_least(1),
    "algo.clip_epsilon": _above(0),
    "algo.entropy_coeff": _at_least(0),
    "algo.critic_coeff": _at_least(0),
    "algo.loss_critic_type": _one_of("l2", "l1", "smooth_l1"),
    "algo.max_grad_norm": _above(0),
    "algo.reward_scale": _above(0),
    "algo.rounds": _at_least(1),
    "algo.eval_every_rounds": _at_least(1),
    "algo.first_policy": _one_of("random", "actor"),
    "algo.ssl_episodes": _at_least(1),
    "algo.ssl_num_envs": _at_least(1),
    "algo.ssl_max_steps": _at_least(1),
    "algo.ssl_epochs": _at_least(1),
    "algo.ssl_batch_size": _at_least(1),
    "algo.ssl_lr": _above(0),
    "algo.bc_kind": _one_of("nll", "mse"),
    "algo.value_coef": _at_least(0),
    "algo.search_gain_weight": _at_least(0),
    "algo.search_gain_hinge": _at_least(0),
    "algo.search_bc_weight": _at_least(0),
    "algo.search_cell_weight": _at_least(0),
    "algo.search_cell_temperature": _at_least(0),
    "algo.search_near": _at_least(0),
    "algo.search_gain_margin": _at_least(0),
    "algo.search_gain_scale": _one_of("initial", "current", "search"),  # paint_rl.learn.gain.GAIN_SCALES
    "collector.name": _one_of("single", "sync", "multiprocess", "ray"),
    "collector.frames_per_batch": _at_least(1),
    "collector.num_workers": _at_least(1),
    "collector.num_cpus": _optional(_at_least(1)),
    "collector.cpus_per_worker": _above(0),
    "collector.gpus_per_worker": _at_least(0),
    "logger.name": _one_of("csv", "tensorboard", "wandb", "none"),
    "eval.every": _at_least(0),
    "eval.n": _at_least(1),
    "eval.max_steps": _at_least(1),
    "eval.t_min": _at_least(0),
}


def _get(cfg: Any, dotted: str) -> tuple[bool, Any]:
    node = cfg
    for part in dotted.split("."):
        if not isinstance(node, (DictConfig, dict)) or part not in node:
            return False, None
        node = node[part]
    return True, node


def unknown_keys(cfg: DictConfig, prefix: str = "") -> list[str]:
    """Keys of ``cfg`` (recursively) that its node's schema dataclass does not declare (``+key=...``)."""
    found: list[str] = []
    schema = OmegaConf.get_type(cfg)
    fields = {f.name for f in dataclasses.fields(schema)} if dataclasses.is_dataclass(schema) else None
    for key in cfg:
        name = f"{prefix}{key}"
        if key == "hydra":
            continue
        if fields is not None and key not in fields:
            found.append(name)
            continue
        value = cfg._get_node(key)
        if isinstance(value, DictConfig) and not value._is_missing() and not value._is_none():
            found.extend(unknown_keys(value, f"{name}."))
    return found


def _fail(key: str, message: str) -> None:
    raise ValueError(f"{key}: {message}")


def _existing(key: str, path: Any, *, folder_ok: bool = True) -> None:
    p = Path(str(path))
    if not p.exists():
        _fail(key, f"{p}: no such file or folder")
    if p.is_dir() and not folder_ok:
        _fail(key, f"{p}: is a folder, expected a file")


def validate(cfg: DictConfig) -> None:
    """Raise ``ValueError`` naming the first bad key of ``cfg`` (a composed training config).

    Nothing is built and nothing is written: call it before the run folder exists.
    """
    extra = unknown_keys(cfg)
    if extra:
        raise ValueError(
            f"unknown config key(s) {', '.join(extra)}: no schema declares them (check the spelling; "
            "keys added with '+' are refused)"
        )
    for key, (ok, must) in RULES.items():
        present, value = _get(cfg, key)
        if present and not ok(value):
            _fail(key, f"must be {must}, got {value!r}")
    _check_relations(cfg)
    _check_files(cfg)


def _check_relations(cfg: DictConfig) -> None:
    present, width = _get(cfg, "env.width_range")
    if present:
        if len(width) != 2 or not all(_num(w) for w in width) or not 0 < width[0] <= width[1]:
            _fail("env.width_range", f"must be [low, high] with 0 < low <= high, got {list(width)}")
        present, size = _get(cfg, "env.canvas_size")
        if present and width[1] > size:
            _fail("env.width_range", f"the widest stroke ({width[1]} px) exceeds env.canvas_size ({size})")
    present, brush = _get(cfg, "env.brush")
    if present:
        from paint_rl.render.brushes import get_brush

        try:
            get_brush(brush)
        except ValueError as exc:
            _fail("env.brush", str(exc))
    has_fpb, fpb = _get(cfg, "collector.frames_per_batch")
    has_mb, mb = _get(cfg, "algo.minibatch_size")
    if has_fpb and has_mb and mb > fpb:
        _fail(
            "algo.minibatch_size",
            f"{mb} exceeds collector.frames_per_batch ({fpb}): a minibatch cannot be larger than the batch",
        )
    has_envs, envs = _get(cfg, "env.num_envs")
    _, workers = _get(cfg, "collector.num_workers")
    workers = workers or 1
    if has_fpb and has_envs and fpb % (workers * envs):
        _fail(
            "collector.frames_per_batch",
            f"{fpb} must be a multiple of collector.num_workers x env.num_envs ({workers} x {envs})",
        )
    present, fine = _get(cfg, "model.fine_channels")
    if present and fine and _get(cfg, "model.name")[1] != "cnn":
        _fail(
            "model.fine_channels",
            f"is a branch of the cnn trunk; model.name={cfg.model.name} has none (use 0)",
        )
    present, prior = _get(cfg, "model.prior")
    if present and prior and _get(cfg, "model.name")[1] != "spatial":
        _fail(
            "model.prior",
            f"builds the spatial mixture around a Gaussian head; model.name={cfg.model.name} is not "
            "spatial (use model=spatial_prior)",
        )
    for key, default in (("model.mix_kernel", 3), ("model.mix_channels", 0)):
        present, value = _get(cfg, key)
        if present and value != default and _get(cfg, "model.name")[1] != "spatial":
            _fail(
                key,
                f"shapes the spatial actor's branch; model.name={cfg.model.name} has none (use {default})",
            )
    present, pick = _get(cfg, "model.pick")
    if present and pick and _get(cfg, "model.name")[1] != "spatial":
        _fail(
            "model.pick",
            f"chooses among the spatial mixture's cells; model.name={cfg.model.name} has none (use 0)",
        )
    present, cell = _get(cfg, "algo.search_cell_weight")
    if present and _num(cell) and cell > 0:
        if _get(cfg, "model.name")[1] != "spatial":
            _fail(
                "algo.search_cell_weight",
                f"chooses among the spatial mixture's cells; model.name={cfg.model.name} has none (use 0)",
            )
        if not _get(cfg, "algo.search_gain_weight")[1]:
            _fail(
                "algo.search_cell_weight",
                "scores the cells' strokes on replayed canvases, kept for gain ascent only: set "
                "algo.search_gain_weight > 0 (or use 0)",
            )
    present, steps = _get(cfg, "eval.report_steps")
    if present and any(
        not isinstance(s, int) or s < 1 for s in steps
    ):  # those past eval.max_steps are dropped
        _fail("eval.report_steps", f"must be stroke counts >= 1, got {list(steps)}")


def _check_files(cfg: DictConfig) -> None:
    present, resume = _get(cfg, "resume")
    if present and resume:
        _check_resume(cfg, resume)
    present, pairs = _get(cfg, "algo.pairs")
    if present and pairs:
        _existing("algo.pairs", pairs, folder_ok=False)
    present, refs = _get(cfg, "env.references")
    if present and refs and refs != "builtin":
        _existing("env.references", refs)
    present, images = _get(cfg, "eval.images")
    if present and images:
        _existing("eval.images", images)


def _check_resume(cfg: DictConfig, resume: Any) -> None:
    """``resume=`` must be a training checkpoint that the run can continue: loaded and checked as
    :meth:`paint_rl.train.session.Run.resume` will (so a bad one fails before the run folder exists)."""
    from paint_rl.train.builders import model_signature
    from paint_rl.train.checkpoint import check_compatible, check_policy, find_checkpoint, load_checkpoint
    from paint_rl.train.session import RESUME_KEYS

    try:
        path = find_checkpoint(resume)
        data = load_checkpoint(path)
        check_policy(data, path)
        check_compatible(data, model_signature(cfg), path)
    except (ValueError, FileNotFoundError) as exc:
        _fail("resume", str(exc))
    missing = [k for k in RESUME_KEYS if k not in data]
    if missing:
        _fail(
            "resume",
            f"{path}: cannot resume from it: it holds no {', '.join(missing)} (a policy export, not a "
            "training checkpoint)",
        )
