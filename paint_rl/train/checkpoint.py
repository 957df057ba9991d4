"""Safe, atomic training checkpoints.

A checkpoint is a ``torch.save`` of tensors and plain Python containers only (state dicts, ints,
strings; the resolved config as a YAML string), so it loads with ``torch.load(weights_only=True)``:
loading a checkpoint can never run code. It is written to a temporary file in the same folder and
moved into place with :func:`os.replace`, so a crash never leaves a half-written checkpoint.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from paint_rl.render.files import torch_save_atomic

log = logging.getLogger(__name__)

__all__ = [
    "BUNDLED_POLICY",
    "DETERMINISTIC_POLICY",
    "FORMAT",
    "POLICY_NAMES",
    "export_policy",
    "check_compatible",
    "check_outputs",
    "check_policy",
    "find_checkpoint",
    "load_checkpoint",
    "load_policy",
    "named_policy",
    "save_checkpoint",
]

FORMAT = "paint_rl.checkpoint/1"
LAST = "last.pt"
ASSETS = Path(__file__).resolve().parents[1] / "assets"
#: The policy trained by the project and shipped inside the package (see paint_rl/assets/README.md).
BUNDLED_POLICY = ASSETS / "policy.pt"
#: The project's best deterministic policy (``--proposals 1``), shipped beside it: the spatial
#: mixture with a selection head fitted offline (docs/search.md, "A selection head"). Its pass costs
#: more than the bundled policy's, so the painter's default stays the bundled one.
DETERMINISTIC_POLICY = ASSETS / "policy_deterministic.pt"
#: Names every command that reads a checkpoint accepts in place of a path (a file or folder of
#: that name in the working directory comes first).
POLICY_NAMES = {"bundled": BUNDLED_POLICY, "deterministic": DETERMINISTIC_POLICY}
#: What a policy export keeps of a training checkpoint.
POLICY_KEYS = ("actor", "critic", "config", "signature", "frames", "iteration", "elapsed", "history")


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus the format tag) to ``path`` atomically."""
    path = torch_save_atomic({"format": FORMAT, **payload}, path)
    _remove_stale_temporaries(path)
    return path


#: A temporary checkpoint file older than this (seconds) was left by a killed writer.
STALE_TMP_SECONDS = 60.0


def _remove_stale_temporaries(path: Path) -> None:
    """Delete ``path.name.*.tmp`` files that a writer killed mid-write left (``kill -9``)."""
    import time

    now = time.time()
    for stale in path.parent.glob(f"{path.name}.*.tmp"):
        try:
            if now - stale.stat().st_mtime > STALE_TMP_SECONDS:
                stale.unlink()
                log.info("removed %s, left by a checkpoint write that was killed", stale)
        except OSError:  # another process removed it, or it is not ours to remove
            pass


def named_policy(path: str | Path) -> Path | None:
    """The shipped policy that ``path`` names (:data:`POLICY_NAMES`), unless a file or folder of
    that name exists; else ``None``."""
    name = str(path)
    return POLICY_NAMES[name] if name in POLICY_NAMES and not Path(path).exists() else None


def find_checkpoint(path: str | Path) -> Path:
    """``path`` itself if a file; ``path/checkpoints/last.pt`` or ``path/last.pt`` if a folder; the
    shipped policy of that name (:data:`POLICY_NAMES`) if neither exists."""
    named = named_policy(path)
    if named is not None:
        if not named.is_file():
            raise FileNotFoundError(f"{named}: this shipped policy is missing from this install")
        return named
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
        raise ValueError(f"{path}: {_load_error(exc)}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{path}: not a paint_rl checkpoint (expected format {FORMAT!r})")
    return data


def _load_error(exc: Exception) -> str:
    """Our one-line reason for a failed ``torch.load(weights_only=True)`` (torch's own message
    suggests ``weights_only=False``, which would run whatever code the file holds)."""
    text = str(exc)
    if "weights only load failed" not in text.lower():
        first = text.strip().splitlines()[0] if text.strip() else ""
        return f"not a loadable paint_rl checkpoint ({type(exc).__name__}: {first})"
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    detail = next((ln for ln in lines if "GLOBAL" in ln), None)
    if detail is not None:
        return (
            "refused: the file holds Python objects besides tensors, and loading it could run code "
            f"({detail[:100]}); paint_rl checkpoints hold only tensors and plain containers"
        )
    after = text.split("WeightsUnpickler error:", 1)
    reason = (
        after[1].strip().splitlines()[0] if len(after) == 2 and after[1].strip() else "not a tensor pickle"
    )
    return f"not a loadable paint_rl checkpoint ({reason})"


def checkpoint_config(data: dict[str, Any], path: str | Path = "checkpoint") -> DictConfig:
    """The resolved run config stored in a checkpoint (``ValueError`` if missing or not YAML)."""
    text = data.get("config")
    if not isinstance(text, str):
        raise ValueError(f"{path}: the checkpoint holds no run config")
    try:
        cfg = OmegaConf.create(text)
    except Exception as exc:  # YAML scanner, parser and constructor errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path}: the checkpoint's config is not valid YAML ({first})") from None
    if not isinstance(cfg, DictConfig):
        raise ValueError(f"{path}: the checkpoint's config is not a mapping")
    for key in ("env.layout", "env.obs_size", "model.name", "model.channels", "model.hidden"):
        if OmegaConf.select(cfg, key, default=None) is None:
            raise ValueError(f"{path}: the checkpoint's config has no {key}")
    return cfg


def _state_dict(data: dict[str, Any], key: str, path: str | Path) -> dict[str, torch.Tensor]:
    """``data[key]`` checked to be a state dict of finite tensors."""
    state = data.get(key)
    if not isinstance(state, dict) or not state:
        raise ValueError(f"{path}: the checkpoint holds no {key} weights")
    for name, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"{path}: {key}.{name} is a {type(value).__name__}, not a tensor")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise ValueError(f"{path}: {key}.{name} holds NaN or infinite weights")
    return state


def _trunk_shapes(cfg: DictConfig) -> dict[str, tuple[int, ...]]:
    """Parameter shapes of the CNN trunk that ``cfg`` builds, computed on the meta device: the
    trunk is the part that grows with the observation size, and on meta it allocates nothing."""
    from paint_rl.learn.models import CNNTrunk
    from paint_rl.train.builders import obs_shape_of

    with torch.device("meta"):
        fine = int(cfg.model.get("fine_channels", 0) or 0)
        trunk = CNNTrunk(obs_shape_of(cfg), int(cfg.model.channels), int(cfg.model.hidden), fine)
    return {k: tuple(v.shape) for k, v in trunk.state_dict().items()}


def _check_trunk(state: dict, expected: dict, key: str, path: str | Path) -> None:
    """Each trunk parameter must be stored (under the module's prefix) with the config's shape."""
    for name, shape in expected.items():
        stored = [v for k, v in state.items() if k == name or k.endswith("." + name)]
        if not stored:
            raise ValueError(f"{path}: the {key} weights hold no {name} (not this model's weights)")
        if any(tuple(v.shape) != shape for v in stored):
            got = next(tuple(v.shape) for v in stored if tuple(v.shape) != shape)
            raise ValueError(f"{path}: {key} {name} has shape {got}, the checkpoint's config builds {shape}")


def check_policy(data: dict[str, Any], path: str | Path = "checkpoint") -> DictConfig:
    """Check a loaded checkpoint's policy without building it; return its config.

    Refuses (``ValueError`` naming ``path``) a checkpoint without actor, critic or a YAML config,
    with non-finite weights, trained for another model signature than its config states, or whose
    config builds a trunk of other shapes than the stored weights (checked on the meta device, so
    a config that asks for huge networks allocates nothing; what is built afterwards is no larger
    than the weights in the file, and :func:`load_policy` loads them strictly).
    """
    cfg = checkpoint_config(data, path)
    actor = _state_dict(data, "actor", path)
    critic = _state_dict(data, "critic", path)
    from paint_rl.train.builders import model_signature

    try:
        signature = model_signature(cfg)
        trunk = _trunk_shapes(cfg)
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise ValueError(f"{path}: the checkpoint's config builds no network ({exc})") from None
    check_compatible(data, signature, path)
    _check_trunk(actor, trunk, "actor", path)
    _check_trunk(critic, trunk, "critic", path)
    return cfg


def check_outputs(actor, critic, cfg: DictConfig, path: str | Path = "checkpoint") -> None:
    """Run the networks on two random observations; refuse non-finite actions or values."""
    from tensordict import TensorDict

    from paint_rl.train.builders import obs_shape_of

    device = next(actor.parameters()).device
    obs = torch.rand((2, *obs_shape_of(cfg)), generator=torch.Generator().manual_seed(0)).to(device)
    td = TensorDict({"observation": obs}, batch_size=[2], device=device)
    with torch.no_grad():
        action = actor(td.clone())["action"]
        value = critic(td.clone())["state_value"]
    for name, out in (("actions", action), ("state values", value)):
        if not bool(torch.isfinite(out).all()):
            raise ValueError(f"{path}: the policy's {name} are NaN or infinite")


def is_gaussian_into_prior(saved: dict, model: dict) -> bool:
    """Whether a checkpoint of model signature ``saved`` warm-starts ``model`` as the Gaussian head and
    trunk of a spatial mixture with ``prior`` (:func:`paint_rl.learn.spatial.spatial_state_from_gaussian`)."""
    return (
        saved.get("name", "cnn") == "cnn"
        and not saved.get("fine_channels", 0)
        and model.get("name") == "spatial"
        and bool(model.get("prior", False))
    )


def check_compatible(
    data: dict[str, Any], signature: dict, path: str | Path = "checkpoint", *, grow: bool = False
) -> None:
    """Raise ``ValueError`` naming the difference if ``data`` was trained for another model signature.

    ``grow=True`` (a warm start, ``algo.init``) also accepts a checkpoint without the trunk's fine
    branch for a config with one: the branch starts at zero (:func:`paint_rl.learn.models.grow_state`);
    and a Gaussian actor's checkpoint (``model.name=cnn``, no fine branch) for a spatial mixture built
    around one (``model.name=spatial model.prior=true``, :func:`is_gaussian_into_prior`).
    """
    from paint_rl.train.builders import WEIGHT_DEFAULTS

    saved = data.get("signature", {})
    problems = []
    if list(saved.get("obs_shape", [])) != list(signature["obs_shape"]):
        problems.append(f"observation shape {saved.get('obs_shape')} != {signature['obs_shape']}")
    around = grow and is_gaussian_into_prior(saved.get("model", {}), signature["model"])
    for key, value in signature["model"].items():
        old = saved.get("model", {}).get(key, WEIGHT_DEFAULTS.get(key))
        if grow and key in ("fine_channels", "pick") and old == 0:
            continue  # the branch or head starts at zero (grow_state)
        if around and key in ("name", "prior", "mix_kernel", "mix_channels"):
            continue  # the Gaussian has no spatial branch: it starts at zero whatever its shape
        if old != value:
            problems.append(f"model.{key} {old!r} != {value!r}")
    if problems:
        raise ValueError(
            f"{path}: incompatible checkpoint (checkpoint vs this config): " + "; ".join(problems)
        )


def export_policy(checkpoint_path: str | Path, out: str | Path) -> Path:
    """Write the policy part of a training checkpoint (no optimiser, schedule or RNG state) to ``out``.

    The checkpoint is first loaded exactly as the painter loads it (:func:`load_policy`), so a
    checkpoint that the painter would refuse is refused here (``ValueError``) and nothing is written.
    """
    path = find_checkpoint(checkpoint_path)
    load_policy(path)
    data = load_checkpoint(path)
    return save_checkpoint(out, {k: data[k] for k in POLICY_KEYS if k in data})


def load_policy(checkpoint_path: str | Path | None = None, device: str | torch.device = "cpu"):
    """``(actor, critic, cfg)`` rebuilt from a checkpoint, in eval mode on ``device``.

    ``checkpoint_path=None`` loads the bundled policy (:data:`BUNDLED_POLICY`).

    ``cfg`` is the run's resolved config (an OmegaConf ``DictConfig``); the actor reads
    ``"observation"`` in ``cfg.env.layout`` and writes ``"action"``, the critic writes ``"state_value"``.

    This is the one loader of every command that reads a policy (``paint``, ``evaluate``,
    ``export-policy``, ``table2``): anything wrong with the file raises ``ValueError`` (or
    ``FileNotFoundError``) naming it, checked before any network is built (:func:`check_policy`),
    and a policy whose outputs are not finite is refused (:func:`check_outputs`).
    """
    from paint_rl.train.builders import build_models

    if checkpoint_path is None:
        if not BUNDLED_POLICY.is_file():
            raise FileNotFoundError(f"{BUNDLED_POLICY}: the bundled policy is missing from this install")
        checkpoint_path = BUNDLED_POLICY
    path = find_checkpoint(checkpoint_path)
    data = load_checkpoint(path, map_location="cpu")
    cfg = check_policy(data, path)
    cfg.device = str(device)
    actor, critic = build_models(cfg)
    try:
        actor.load_state_dict(data["actor"])
        critic.load_state_dict(data["critic"])
    except RuntimeError as exc:  # check_policy compares names and shapes; this is a last guard
        raise ValueError(f"{path}: the weights do not fit the checkpoint's config ({exc})") from None
    actor.eval(), critic.eval()
    check_outputs(actor, critic, cfg, path)
    return actor, critic, cfg
