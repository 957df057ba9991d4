"""Safe, atomic training checkpoints.

A checkpoint is a ``torch.save`` of tensors and plain Python containers only (state dicts, ints,
strings; the resolved config as a YAML string), so it loads with ``torch.load(weights_only=True)``:
loading a checkpoint can never run code. It is written to a temporary file in the same folder and
moved into place with :func:`os.replace`, so a crash never leaves a half-written checkpoint.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)

__all__ = [
    "BUNDLED_POLICY",
    "FORMAT",
    "export_policy",
    "check_compatible",
    "find_checkpoint",
    "load_checkpoint",
    "load_policy",
    "save_checkpoint",
]

FORMAT = "paint_rl.checkpoint/1"
LAST = "last.pt"
#: The policy trained by the project and shipped inside the package (see paint_rl/assets/README.md).
BUNDLED_POLICY = Path(__file__).resolve().parents[1] / "assets" / "policy.pt"
#: What a policy export keeps of a training checkpoint.
POLICY_KEYS = ("actor", "critic", "config", "signature", "frames", "iteration", "elapsed", "history")


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus the format tag) to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save({"format": FORMAT, **payload}, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def find_checkpoint(path: str | Path) -> Path:
    """``path`` itself if a file; ``path/checkpoints/last.pt`` or ``path/last.pt`` if a folder."""
    path = Path(path)
    if path.is_dir():
        for candidate in (path / "checkpoints" / LAST, path / LAST):
            if candidate.is_file():
                return candidate
        raise FileNotFoundError(f"{path}: no checkpoints/{LAST} in this folder")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True``; a file of another kind raises ``ValueError``."""
    path = find_checkpoint(path)
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # unpickling errors come in many types
        raise ValueError(f"{path}: not a loadable paint_rl checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{path}: not a paint_rl checkpoint (expected format {FORMAT!r})")
    return data


def checkpoint_config(data: dict[str, Any]) -> DictConfig:
    """The resolved run config stored in a checkpoint."""
    return OmegaConf.create(data["config"])


def check_compatible(data: dict[str, Any], signature: dict, path: str | Path = "checkpoint") -> None:
    """Raise ``ValueError`` naming the difference if ``data`` was trained for another model signature."""
    saved = data.get("signature", {})
    problems = []
    if list(saved.get("obs_shape", [])) != list(signature["obs_shape"]):
        problems.append(f"observation shape {saved.get('obs_shape')} != {signature['obs_shape']}")
    for key, value in signature["model"].items():
        old = saved.get("model", {}).get(key)
        if old != value:
            problems.append(f"model.{key} {old!r} != {value!r}")
    if problems:
        raise ValueError(
            f"{path}: incompatible checkpoint (checkpoint vs this config): " + "; ".join(problems)
        )


def export_policy(checkpoint_path: str | Path, out: str | Path) -> Path:
    """Write the policy part of a training checkpoint (no optimiser, schedule or RNG state) to ``out``."""
    data = load_checkpoint(checkpoint_path)
    return save_checkpoint(out, {k: data[k] for k in POLICY_KEYS if k in data})


def load_policy(checkpoint_path: str | Path | None = None, device: str | torch.device = "cpu"):
    """``(actor, critic, cfg)`` rebuilt from a checkpoint, in eval mode on ``device``.

    ``checkpoint_path=None`` loads the bundled policy (:data:`BUNDLED_POLICY`).

    ``cfg`` is the run's resolved config (an OmegaConf ``DictConfig``); the actor reads
    ``"observation"`` in ``cfg.env.layout`` and writes ``"action"``, the critic writes ``"state_value"``.
    """
    from paint_rl.train.builders import build_models, model_signature

    if checkpoint_path is None:
        if not BUNDLED_POLICY.is_file():
            raise FileNotFoundError(f"{BUNDLED_POLICY}: the bundled policy is missing from this install")
        checkpoint_path = BUNDLED_POLICY
    path = find_checkpoint(checkpoint_path)
    data = load_checkpoint(path, map_location=device)
    cfg = checkpoint_config(data)
    cfg.device = str(device)
    check_compatible(data, model_signature(cfg), path)
    actor, critic = build_models(cfg)
    actor.load_state_dict(data["actor"])
    critic.load_state_dict(data["critic"])
    return actor.eval(), critic.eval(), cfg
