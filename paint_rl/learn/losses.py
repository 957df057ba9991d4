"""Self-supervised losses (docs/design.md, section 4, step 3): behaviour cloning and value regression.

* :func:`make_bc_loss`: TorchRL's :class:`~torchrl.objectives.BCLoss` on actions clamped into
  ``[eps, 1 - eps]``. ``kind="nll"`` (default) is the negative log-likelihood of the demonstrated
  action under the policy's distribution; ``kind="mse"`` is the paper's Eq. 5, the squared error of
  the policy's deterministic action (for a TanhNormal, the squashed mean).
* :class:`ValueRegressionLoss`: the critic's ``state_value`` regressed on the relabelled return
  ``q^`` (``value_target``), returning ``loss_value``.
* :func:`ssl_phase`: both, trained together over a replay buffer of relabelled samples.
* :func:`save_pairs` / :func:`load_pairs`: a file format for ``(observation, action)`` pairs, the
  expert-data path of the paper (any demonstrations cloned through the same loss).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.data import ReplayBuffer, TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import SamplerWithoutReplacement
from torchrl.envs import Transform
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import BCLoss, LossModule
from torchrl.objectives.utils import distance_loss

log = logging.getLogger(__name__)

__all__ = [
    "ClampedBCLoss",
    "PairsError",
    "ValueRegressionLoss",
    "cloning_parameters",
    "load_pairs",
    "make_bc_loss",
    "save_pairs",
    "ssl_phase",
]

#: Demonstrated actions are clamped into [ACTION_EPS, 1 - ACTION_EPS]: at exactly 0 or 1 the
#: TanhNormal's log-density is unbounded (measured 78.6 against 0.25 a little inside).
ACTION_EPS = 1e-3


class ClampedBCLoss(BCLoss):
    """:class:`~torchrl.objectives.BCLoss` on demonstrated actions clamped into ``[eps, 1 - eps]``.

    Args:
        actor_network: a ``ProbabilisticActor`` on ``[0, 1]^A`` (TanhNormal with ``low=0``,
            ``high=1``, or any distribution with ``loc``/``scale`` parameters).
        kind: ``"nll"`` (log-likelihood) or ``"mse"`` (Eq. 5, on the deterministic action).
        eps: the clamp margin.
        reduction: ``"mean"``, ``"sum"`` or ``"none"``, as in ``BCLoss``.
    """

    target_actor_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        *,
        kind: Literal["nll", "mse"] = "nll",
        eps: float = ACTION_EPS,
        reduction: Literal["mean", "sum", "none"] = "mean",
    ):
        if kind not in ("nll", "mse"):
            raise ValueError(f"kind must be 'nll' or 'mse', got {kind!r}")
        if not 0.0 <= eps < 0.5:
            raise ValueError(f"eps must lie in [0, 0.5), got {eps}")
        if kind == "nll" and not any(
            k in actor_network.out_keys for k in ("loc", "scale", "logits", "probs")
        ):
            # BCLoss picks its NLL path from these names and silently falls back to MSE otherwise.
            raise ValueError(
                "kind='nll' needs an actor whose distribution parameters are written at 'loc'/'scale' "
                f"(BCLoss's NLL path); this actor writes {actor_network.out_keys}. Use kind='mse'."
            )
        super().__init__(actor_network, loss_function="mse" if kind == "mse" else None, reduction=reduction)
        self.kind = kind
        self.eps = float(eps)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``loss_bc`` on ``tensordict`` (observations and demonstrated actions)."""
        key = self.tensor_keys.action
        td = tensordict.copy()
        td.set(key, td.get(key).clamp(self.eps, 1.0 - self.eps))
        # For "mse" the actor's prediction must be its deterministic action, whatever the
        # ambient exploration type; "nll" reads the distribution and ignores the sample.
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return super().forward(td)


def make_bc_loss(
    actor: TensorDictModule, kind: Literal["nll", "mse"] = "nll", *, eps: float = ACTION_EPS
) -> ClampedBCLoss:
    """The behaviour-cloning loss of ``actor`` (see :class:`ClampedBCLoss`); output ``loss_bc``."""
    return ClampedBCLoss(actor, kind=kind, eps=eps)


class ValueRegressionLoss(LossModule):
    """Regress the critic's value on a target return: ``loss_value = coef * d(V(o), q^)``.

    Args:
        critic_network: a module reading the observation and writing ``state_value``.
        loss_function: ``"l2"``, ``"smooth_l1"`` or ``"l1"`` (:func:`torchrl.objectives.utils.distance_loss`).
        coef: weight of the loss.

    Keys (``set_keys``): ``value`` (the critic's output, ``"state_value"``) and ``value_target``
    (``"value_target"``, written by :class:`~paint_rl.learn.relabel.GoalRelabel`).
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys of the loss.

        Attributes:
            value: the critic's prediction.
            value_target: the regression target.
        """

        value: NestedKey = "state_value"
        value_target: NestedKey = "value_target"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_value"]

    critic_network: TensorDictModule
    critic_network_params: TensorDictParams
    target_critic_network_params: TensorDictParams

    def __init__(
        self,
        critic_network: TensorDictModule,
        *,
        loss_function: Literal["l2", "smooth_l1", "l1"] = "l2",
        coef: float = 1.0,
    ):
        super().__init__()
        if loss_function not in ("l2", "smooth_l1", "l1"):
            raise ValueError(f"loss_function must be 'l2', 'smooth_l1' or 'l1', got {loss_function!r}")
        self.convert_to_functional(critic_network, "critic_network")
        self.loss_function = loss_function
        self.coef = float(coef)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list[NestedKey]:
        return [*self.critic_network.in_keys, self.tensor_keys.value_target]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``loss_value`` (a scalar) on a batch holding the observation and ``value_target``."""
        target = tensordict.get(self.tensor_keys.value_target, None)
        if target is None:
            raise KeyError(f"ValueRegressionLoss: the batch has no {self.tensor_keys.value_target!r} entry")
        td = tensordict.copy()
        with self.critic_network_params.to_module(self.critic_network):
            td = self.critic_network(td)
        value = td.get(self.tensor_keys.value)
        loss = distance_loss(value, target.to(value.dtype).reshape(value.shape), self.loss_function)
        return TensorDict({"loss_value": self.coef * loss.mean()})


def _batches(data: TensorDictBase | ReplayBuffer, batch_size: int, generator, transform):
    """A replay buffer over ``data`` and the number of sampled batches that make one epoch."""
    if isinstance(data, ReplayBuffer):
        if transform is not None:
            raise ValueError("give the transform to the replay buffer itself (ReplayBuffer(transform=...))")
        return data, math.ceil(len(data) / batch_size)
    if not isinstance(data, TensorDictBase) or data.batch_dims != 1:
        raise ValueError(f"data must be a flat (N,) TensorDict or a ReplayBuffer, got {type(data).__name__}")
    rb = TensorDictReplayBuffer(
        storage=TensorStorage(data),  # wraps the samples without copying them
        sampler=SamplerWithoutReplacement(drop_last=False),
        batch_size=batch_size,
        transform=transform,
        generator=generator,
    )
    return rb, math.ceil(data.shape[0] / batch_size)


def cloning_parameters(actor: torch.nn.Module, critic: torch.nn.Module | None) -> list[torch.nn.Parameter]:
    """The parameters a cloning phase trains: the actor's and the critic's, each once (a shared
    trunk appears in both)."""
    return list({id(p): p for m in (actor, critic) if m is not None for p in m.parameters()}.values())


def ssl_phase(
    actor: TensorDictModule,
    critic: TensorDictModule | None,
    data: TensorDictBase | ReplayBuffer,
    *,
    epochs: int = 4,
    batch_size: int = 256,
    lr: float = 3e-4,
    generator: torch.Generator | None = None,
    bc_kind: Literal["nll", "mse"] = "nll",
    value_coef: float = 1.0,
    max_grad_norm: float | None = 1.0,
    optimizer: torch.optim.Optimizer | None = None,
    transform: Transform | None = None,
) -> dict[str, float]:
    """Behaviour cloning (and value regression) on relabelled samples: docs/design.md, section 4, step 3.

    Each update minimises ``loss_bc + value_coef * loss_value`` on one sampled batch; an epoch is
    ``ceil(N / batch_size)`` updates.

    Args:
        actor: the policy (a ``ProbabilisticActor`` reading ``"observation"``, writing ``"action"``).
        critic: the value network (writing ``"state_value"``), or ``None`` to clone only (the
            expert-data path).
        data: relabelled samples (:func:`~paint_rl.learn.relabel.relabel_trajectories`, or
            :func:`load_pairs`): a flat TensorDict or a replay buffer of them.
        epochs: passes over the data.
        batch_size: samples per update.
        lr: Adam learning rate (ignored when ``optimizer`` is given).
        generator: seeds the sampling order of a TensorDict ``data``.
        bc_kind: ``"nll"`` or ``"mse"`` (:class:`ClampedBCLoss`).
        value_coef: weight of the value loss.
        max_grad_norm: gradient clipping (``None``: off).
        optimizer: an optimizer over the actor's (and critic's) parameters, e.g. the trainer's, to
            keep its state across phases; by default a fresh Adam.
        transform: applied to each sampled batch of a TensorDict ``data``, e.g. a
            :class:`~paint_rl.envs.transforms.PaintObservation` when the samples hold the state.

    Returns:
        ``train/bc_loss`` and ``train/value_loss`` (means over the last epoch), the same over the
        first epoch (``train/bc_loss_first_epoch``, ...), ``train/grad_norm`` (last epoch mean),
        ``train/ssl_samples``, ``train/ssl_updates`` and ``time/ssl_s``.
    """
    if epochs < 1 or batch_size < 1:
        raise ValueError(f"epochs and batch_size must be >= 1, got {epochs} and {batch_size}")
    n = len(data) if isinstance(data, ReplayBuffer) else data.shape[0]
    if n == 0:
        raise ValueError("ssl_phase got no samples (were all trajectories dropped by the relabel?)")
    start = time.perf_counter()
    rb, per_epoch = _batches(data, batch_size, generator, transform)
    bc_loss = make_bc_loss(actor, bc_kind)
    value_loss = ValueRegressionLoss(critic, coef=value_coef) if critic is not None else None
    params = cloning_parameters(actor, critic)
    if optimizer is None:
        optimizer = torch.optim.Adam(params, lr=lr)

    history: list[dict[str, float]] = []
    for _ in range(epochs):
        sums = {"bc": 0.0, "value": 0.0, "grad": 0.0}
        for _ in range(per_epoch):
            batch = rb.sample(batch_size)
            loss_bc = bc_loss(batch)["loss_bc"]
            loss = loss_bc
            if value_loss is not None:
                loss_v = value_loss(batch)["loss_value"]
                loss = loss + loss_v
                sums["value"] += float(loss_v.detach())
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            norm = torch.nn.utils.clip_grad_norm_(params, max_grad_norm if max_grad_norm else float("inf"))
            optimizer.step()
            sums["bc"] += float(loss_bc.detach())
            sums["grad"] += float(norm)
        history.append({k: v / per_epoch for k, v in sums.items()})
        log.debug("ssl epoch: bc %.4f value %.5f", history[-1]["bc"], history[-1]["value"])

    metrics = {
        "train/bc_loss": history[-1]["bc"],
        "train/bc_loss_first_epoch": history[0]["bc"],
        "train/grad_norm": history[-1]["grad"],
        "train/ssl_samples": float(n),
        "train/ssl_updates": float(epochs * per_epoch),
        "time/ssl_s": time.perf_counter() - start,
    }
    if value_loss is not None:
        metrics["train/value_loss"] = history[-1]["value"]
        metrics["train/value_loss_first_epoch"] = history[0]["value"]
    return metrics


# ---------------------------------------------------------------------- expert (o, a) pairs
class PairsError(ValueError):
    """A file that does not hold ``(observation, action)`` pairs in the documented format."""


PAIRS_FORMAT = "paint_rl.pairs/1"
PAIRS_SUFFIXES = (".pt", ".npz")


def save_pairs(path: str | Path, observation: Tensor, action: Tensor, *, meta: dict | None = None) -> Path:
    """Write ``(observation, action)`` pairs for :func:`load_pairs`.

    Format: ``.pt`` is a ``torch.save`` of ``{"format": "paint_rl.pairs/1", "observation": (N, ...)
    float tensor, "action": (N, A) float tensor in [0, 1], "meta": {str: str | int | float}}``,
    readable with ``torch.load(weights_only=True)`` (no pickled code). ``.npz`` holds the arrays
    ``observation`` and ``action`` (and ``format``), readable with ``allow_pickle=False``.

    Args:
        path: a ``.pt`` or ``.npz`` file.
        observation: ``(N, ...)`` observations (e.g. ``(N, 12, 41, 41)``).
        action: ``(N, A)`` actions in [0, 1].
        meta: small facts to keep with the data (e.g. ``{"layout": "stacked", "size": 41}``).
    """
    path = Path(path)
    obs, act = torch.as_tensor(observation).float().cpu(), torch.as_tensor(action).float().cpu()
    _check_pairs(obs, act, path)
    meta = dict(meta or {})
    for k, v in meta.items():
        if not isinstance(k, str) or not isinstance(v, str | int | float | bool):
            raise ValueError(f"meta must map strings to str/int/float/bool, got {k!r}: {type(v).__name__}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".pt":
        torch.save({"format": PAIRS_FORMAT, "observation": obs, "action": act, "meta": meta}, path)
    elif path.suffix == ".npz":
        np.savez(path, observation=obs.numpy(), action=act.numpy(), format=np.array(PAIRS_FORMAT))
    else:
        raise ValueError(f"{path}: pairs are saved as {' or '.join(PAIRS_SUFFIXES)}, not {path.suffix!r}")
    log.info("saved %d (observation, action) pairs to %s", obs.shape[0], path)
    return path


def load_pairs(path: str | Path) -> TensorDict:
    """Read pairs written by :func:`save_pairs` (or any file in that format) as a flat TensorDict.

    ``.pt`` files are memory-mapped (``torch.load(mmap=True, weights_only=True)``): the
    observations are paged in as batches are sampled, not read whole.

    Returns:
        ``TensorDict(observation=(N, ...), action=(N, A), batch_size=[N])``.

    Raises:
        FileNotFoundError: no such file.
        PairsError: an unknown suffix, an unreadable file, missing or malformed entries.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such pairs file")
    if path.suffix == ".pt":
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
        except Exception as exc:  # torch raises many types for a bad file
            raise PairsError(f"{path}: not a readable torch file of pairs ({exc})") from exc
        if not isinstance(blob, dict):
            raise PairsError(
                f"{path}: expected a dict with 'observation' and 'action', got {type(blob).__name__}"
            )
        obs, act = blob.get("observation"), blob.get("action")
    elif path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except Exception as exc:
            raise PairsError(f"{path}: not a readable .npz file of pairs ({exc})") from exc
        obs, act = arrays.get("observation"), arrays.get("action")
        obs = None if obs is None else torch.from_numpy(obs)
        act = None if act is None else torch.from_numpy(act)
    else:
        raise PairsError(f"{path}: pairs files end in {' or '.join(PAIRS_SUFFIXES)}, not {path.suffix!r}")
    for name, value in (("observation", obs), ("action", act)):
        if not isinstance(value, Tensor):
            raise PairsError(f"{path}: no {name!r} array/tensor in the file")
    _check_pairs(obs, act, path)
    return TensorDict(observation=obs.float(), action=act.float(), batch_size=[obs.shape[0]])


def _check_pairs(obs: Tensor, act: Tensor, path: Path) -> None:
    if obs.ndim < 2 or act.ndim != 2:
        raise PairsError(
            f"{path}: observation must be (N, ...) and action (N, A); got {tuple(obs.shape)} and {tuple(act.shape)}"
        )
    if obs.shape[0] != act.shape[0]:
        raise PairsError(f"{path}: {obs.shape[0]} observations but {act.shape[0]} actions")
    if obs.shape[0] == 0:
        raise PairsError(f"{path}: no pairs")
    if not bool(torch.isfinite(act).all()):
        raise PairsError(f"{path}: actions hold NaN or infinite values")
    if bool((act < 0).any()) or bool((act > 1).any()):
        raise PairsError(
            f"{path}: actions must lie in [0, 1] (found {float(act.min()):.3g} to {float(act.max()):.3g})"
        )
