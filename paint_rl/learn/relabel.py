"""Goal relabelling (LPaintB self-supervision, docs/design.md, section 4): the final canvas becomes the goal.

A painting trajectory ``s_0, a_0, s_1, ..., s_T`` that failed to reproduce its reference ``s*`` is
a perfect demonstration of how to paint the canvas it did reach. :class:`GoalRelabel` rewrites a
batch of collected trajectories as if each had been painted towards its own final canvas ``s_T``:

* ``target`` (root and ``"next"``) becomes ``s_T``;
* ``o^_j = Obs(s_j, s_T)`` is recomputed through :class:`~paint_rl.envs.transforms.PaintObservation`
  (the env's own observation transform), root and ``"next"``;
* ``r^_j = (L(s_j, s_T) - L(s_{j+1}, s_T)) / L(s_0, s_T)`` goes to ``("next", "reward")``, with
  ``L`` the env's :func:`~paint_rl.envs.sim.l2_loss`. This is the sign of the paper's reward equation
  (an improving stroke is rewarded); Algorithm 1 of the paper prints the opposite sign. The
  rewards of a kept trajectory sum to ``(L(s_0, s_T) - L(s_T, s_T)) / L(s_0, s_T) = 1``;
* ``q^_j = sum_{k >= j} gamma^(k - j) r^_k`` goes to ``"value_target"`` (the key the value
  regression and TorchRL's PPO losses read);
* ``initial_loss`` and ``loss`` (root and ``"next"``) are recomputed against ``s_T``, and
  ``("next", "done")`` / ``("next", "terminated")`` are set on each trajectory's last step (the
  relabelled episode ends at its goal).

Trajectories whose ``L(s_0, s_T)`` is at or under ``min_initial_loss`` (nothing visible was
painted) carry no signal and are dropped.

**Input layouts.** The time dimension is the last batch dimension. Within it, trajectories are
delimited by ``("next", "done")`` and, where present, by the ``("collector", "mask")`` of valid
steps. This covers:

* ``Collector(..., trajs_per_batch=N, traj_format="padded")``: ``(N, Tmax)`` with a mask, one
  complete trajectory per row;
* ``Collector(..., traj_format="cat")``: ``(sum T_i,)``, trajectories back to back;
* ``env.rollout(T, policy, break_when_any_done=False)`` and fixed-frame collector batches:
  ``(B, T)``, each row holding consecutive episodes of one env (auto-reset after ``done``).

A piece of an episode (the head cut off by a collector batch boundary, or the tail still running
when a rollout stops) is relabelled as a trajectory of its own: every reached canvas is a valid
goal for the strokes that led to it. ``complete_only=True`` keeps only pieces that start at
``step_count == 0`` and end with ``done``.

**Output layout.** Padded by default: ``(N', Lmax)`` with ``N'`` the kept trajectories, one per
row, in input order, ``Lmax`` the longest kept trajectory, padded slots zero, and a boolean mask
of valid steps at ``mask_key``. With ``out_format="flat"`` (and :meth:`GoalRelabel.relabel_flat`): the kept steps
only, ``(M',)``, trajectories back to back and delimited by ``("next", "done")``, a layout the
transform itself reads again. The work is done on the valid steps only, so padding costs memory
only where a padded output is asked for. :func:`relabel_trajectories` returns flat samples for a
replay buffer.

The transform works on a tensordict directly (``relabel(td)``), as a collector's ``postproc``
(``Collector(..., trajs_per_batch=N, postproc=GoalRelabel(...))``, as TorchRL's ``MultiStep`` is
used) and as a sampling transform of a replay buffer whose storage holds whole trajectories. On an
env it raises at the first reset or step, as TorchRL's buffer-only transforms do.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.envs import Compose, EnvBase, Transform
from torchrl.objectives.value.functional import reward2go

from paint_rl.envs.observation import observation_shape
from paint_rl.envs.sim import MIN_INITIAL_LOSS, l2_loss
from paint_rl.envs.transforms import PaintObservation

log = logging.getLogger(__name__)

__all__ = ["GoalRelabel", "flatten_relabelled", "relabel_trajectories"]


class GoalRelabel(Transform):
    """Relabels whole painting trajectories with their final canvas as the goal (module docs).

    Args:
        in_keys: ``(canvas, target, position)`` keys of the env's state (``target`` is rewritten).
        out_keys: ``(observation, reward, return)`` keys: the observation written at the root and
            under ``"next"``, the reward under ``"next"``, the discounted return ``q^`` at the root.
            Default ``("observation", "reward", "value_target")``.
        gamma: discount of ``q^``.
        observation: a :class:`~paint_rl.envs.transforms.PaintObservation` (e.g. the env's) whose
            ``layout`` and ``size`` are used; otherwise ``layout`` and ``size`` are.
        layout: observation layout when ``observation`` is not given.
        size: observation view side when ``observation`` is not given.
        min_initial_loss: trajectories with ``L(s_0, s_T) <= min_initial_loss`` are dropped.
        complete_only: keep only trajectories that start at ``step_count == 0`` and end with done.
        out_format: ``"padded"`` (``(N', Lmax)`` plus the mask) or ``"flat"`` (the kept steps,
            ``(M',)``, trajectories back to back and delimited by done: no padding in memory).
        mask_key: key of the valid-step mask, read when present and always written.
        done_key: the ``"next"`` done key that delimits trajectories.
        loss_keys: ``(initial_loss, loss)`` keys recomputed against the goal where present.

    Raises:
        ValueError: when put on an env (it needs whole trajectories), or when a batch lacks a key.
    """

    ENV_ERR = (
        "GoalRelabel works on collected trajectories and replay buffers only, not on an env: it "
        "needs each trajectory's final canvas. Apply it to a collector's batches or give it to a "
        "ReplayBuffer(transform=...)."
    )

    def __init__(
        self,
        in_keys: Sequence[NestedKey] = ("canvas", "target", "position"),
        out_keys: Sequence[NestedKey] = ("observation", "reward", "value_target"),
        *,
        gamma: float = 0.99,
        observation: PaintObservation | None = None,
        layout: str = "stacked",
        size: int = 41,
        min_initial_loss: float = MIN_INITIAL_LOSS,
        complete_only: bool = False,
        out_format: Literal["padded", "flat"] = "padded",
        mask_key: NestedKey = ("collector", "mask"),
        done_key: NestedKey = "done",
        loss_keys: Sequence[NestedKey] = ("initial_loss", "loss"),
    ):
        if len(in_keys) != 3 or len(out_keys) != 3:
            raise ValueError(
                "GoalRelabel takes 3 in_keys (canvas, target, position) and 3 out_keys "
                "(observation, reward, return)"
            )
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
        if out_format not in ("padded", "flat"):
            raise ValueError(f"out_format must be 'padded' or 'flat', got {out_format!r}")
        if min_initial_loss < 0:
            raise ValueError(f"min_initial_loss must be >= 0, got {min_initial_loss}")
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        if observation is not None:
            layout, size = observation.layout, observation.size
        # The env's own observation code, with this transform's keys: no second copy of Obs().
        self.observe = PaintObservation(in_keys, out_keys[:1], layout=layout, size=size)
        self.gamma = float(gamma)
        self.min_initial_loss = float(min_initial_loss)
        self.complete_only = bool(complete_only)
        self.out_format = out_format
        self.mask_key = mask_key
        self.done_key = done_key
        self.loss_keys = tuple(loss_keys)

    @classmethod
    def from_env(cls, env: EnvBase, **kwargs) -> GoalRelabel:
        """A relabel matching the :class:`~paint_rl.envs.transforms.PaintObservation` of ``env``."""
        transform = getattr(env, "transform", None)
        found = [
            t
            for t in (transform if isinstance(transform, Compose) else [transform])
            if isinstance(t, PaintObservation)
        ]
        if not found:
            raise ValueError(f"{type(env).__name__} has no PaintObservation transform to copy")
        obs = found[-1]
        kwargs.setdefault("in_keys", obs.in_keys)
        kwargs.setdefault("out_keys", [obs.out_keys[0], "reward", "value_target"])
        return cls(observation=obs, **kwargs)

    # ------------------------------------------------------------------ refuse envs
    # As TorchRL's own buffer-only transforms (``MultiStepTransform``): an env path (step or reset)
    # raises, and so does a forward call while the transform has an env parent.
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise ValueError(self.ENV_ERR)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        raise ValueError(self.ENV_ERR)

    # ------------------------------------------------------------------ relabel
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Relabel a batch of trajectories: padded ``(N', Lmax)`` output, or flat with ``out_format="flat"``."""
        if self.parent is not None:
            raise ValueError(self.ENV_ERR)
        flat, seg, local, lengths = self._relabel(tensordict)
        if self.out_format == "flat":
            return flat
        # Pad: row i holds trajectory i; padded slots are zeros (as the collector's) and masked out.
        width = int(lengths.max()) if lengths.numel() else 0
        offsets = torch.arange(width, device=lengths.device)
        mask = offsets[None] < lengths[:, None]
        first = (local == 0).nonzero()[:, 0]
        index = torch.where(mask, first[:, None] + offsets[None], first[:, None])
        out = flat[index].apply(lambda x: x.masked_fill(~mask.view(*mask.shape, *[1] * (x.ndim - 2)), 0))
        out.set(self.mask_key, mask)
        return out

    def relabel_flat(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Relabel and return the kept steps only, ``(M',)``, trajectories back to back (no padding)."""
        return self._relabel(tensordict)[0]

    def _relabel(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, Tensor, Tensor, Tensor]:
        """Relabelled kept steps ``(M,)``, their trajectory ids and in-trajectory indices, and lengths."""
        canvas_key, target_key, position_key = self.in_keys
        obs_key, reward_key, return_key = self.out_keys
        next_canvas = ("next", canvas_key)
        for key in (canvas_key, position_key, next_canvas, ("next", position_key), ("next", self.done_key)):
            if key not in tensordict.keys(True):
                raise ValueError(
                    f"GoalRelabel: the batch has no {key!r} entry (keys: {list(tensordict.keys())})"
                )
        if tensordict.batch_dims == 0:
            raise ValueError("GoalRelabel needs a time dimension (the last batch dimension)")

        flat, seg, local, lengths = self._split(tensordict.exclude(obs_key, ("next", obs_key)))
        ends = local == lengths[seg] - 1

        # Goal s_T and the losses L(s_j, s_T) (root) and L(s_{j+1}, s_T) ("next"), per step.
        goal = flat.get(next_canvas)[ends]  # trajectories in order: ends appear in order
        goal_steps = goal[seg]
        loss_before = l2_loss(flat.get(canvas_key), goal_steps)
        loss_after = l2_loss(flat.get(next_canvas), goal_steps)
        initial = loss_before[local == 0]  # (N, 1)

        keep = initial[:, 0] > self.min_initial_loss
        if self.complete_only:
            keep &= flat.get(("next", self.done_key))[ends].reshape(-1).bool()
            if "step_count" in flat:
                keep &= flat.get("step_count")[local == 0].reshape(-1) == 0
        if not bool(keep.all()):
            log.debug("GoalRelabel dropped %d of %d trajectories", int((~keep).sum()), keep.numel())
            step_keep = keep[seg]
            renumber = torch.cumsum(keep.long(), 0) - 1
            flat, local, ends, goal_steps = (
                flat[step_keep],
                local[step_keep],
                ends[step_keep],
                goal_steps[step_keep],
            )
            loss_before, loss_after = loss_before[step_keep], loss_after[step_keep]
            seg = renumber[seg[step_keep]]
            lengths, initial = lengths[keep], initial[keep]

        reward = (loss_before - loss_after) / initial[seg]
        # q^: the steps are trajectories back to back, each ending on its goal step.
        returns = reward2go(reward, ends[:, None], self.gamma, time_dim=-2) if reward.numel() else reward

        flat.set(target_key, goal_steps)
        flat.set(("next", target_key), goal_steps.clone())
        flat.set(("next", reward_key), reward)
        flat.set(return_key, returns)
        done_dtype = flat.get(("next", self.done_key)).dtype
        flat.set(("next", self.done_key), ends[:, None].to(done_dtype))
        if ("next", "terminated") in flat.keys(True):
            flat.set(("next", "terminated"), ends[:, None].to(done_dtype))
        if len(self.loss_keys) == 2:
            initial_key, loss_key = self.loss_keys
            for prefix in ((), ("next",)):
                if (*prefix, initial_key) in flat.keys(True):
                    flat.set((*prefix, initial_key), initial[seg])
            if loss_key in flat:
                flat.set(loss_key, loss_before)
            if ("next", loss_key) in flat.keys(True):
                flat.set(("next", loss_key), loss_after)
        if flat.shape[0] == 0:  # every trajectory dropped: empty observations of the right shape
            empty = goal_steps.new_zeros((0, *observation_shape(self.observe.layout, self.observe.size)))
            flat.set(obs_key, empty)
            flat.set(("next", obs_key), empty.clone())
        else:
            self.observe(flat)
            self.observe(flat.get("next"))
        return flat, seg, local, lengths

    def _split(self, td: TensorDictBase) -> tuple[TensorDictBase, Tensor, Tensor, Tensor]:
        """The valid steps ``(M,)`` in order, with their trajectory ids, in-trajectory indices and
        the trajectory lengths."""
        time = td.shape[-1]
        everything = td.reshape(-1)
        size = everything.shape[0]
        valid = td.get(self.mask_key, None)
        valid = (
            torch.ones(size, dtype=torch.bool, device=everything.device)
            if valid is None
            else valid.reshape(-1).bool()
        )
        if not bool(valid.any()):
            raise ValueError("GoalRelabel: the batch holds no valid step")
        done = everything.get(("next", self.done_key)).reshape(size, -1).any(-1)
        # A trajectory starts at a row start, after an invalid step, or after a done step.
        prev_ok = torch.roll(valid & ~done, 1)
        first_in_row = torch.arange(size, device=valid.device) % time == 0
        start = valid & (first_in_row | ~prev_ok)
        positions = valid.nonzero()[:, 0]
        seg = (torch.cumsum(start.long(), 0) - 1)[positions]
        local = positions - start.nonzero()[:, 0][seg]
        lengths = torch.bincount(seg, minlength=int(start.sum()))
        flat = everything[positions]
        if self.mask_key in flat.keys(True):
            flat = flat.exclude(self.mask_key)
        return flat, seg, local, lengths

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(gamma={self.gamma}, layout={self.observe.layout!r}, "
            f"size={self.observe.size}, min_initial_loss={self.min_initial_loss})"
        )


def relabel_trajectories(
    td: TensorDictBase,
    relabel: GoalRelabel | None = None,
    *,
    with_observation: bool = True,
    keys: Sequence[NestedKey] = (),
    **kwargs,
) -> TensorDictBase:
    """Relabel trajectories and flatten their valid steps into ``(M,)`` samples for a replay buffer.

    Args:
        td: trajectories in any layout :class:`GoalRelabel` reads.
        relabel: the transform to use; built from ``kwargs`` when ``None``.
        with_observation: keep the relabelled observation ``o^`` (``"observation"``). With
            ``False`` the samples carry the state (``canvas``, relabelled ``target``, ``position``)
            instead (half the memory of a stacked observation); a
            :class:`~paint_rl.envs.transforms.PaintObservation` on the buffer then builds ``o^`` for
            each sampled batch.
        keys: further keys to keep.
        **kwargs: :class:`GoalRelabel` options when ``relabel`` is ``None``.

    Returns:
        A flat tensordict with ``observation`` (or the state), ``action``, ``value_target`` (q^),
        ``("next", "reward")`` (r^) and ``step_count``; empty (``M = 0``) when every trajectory
        was dropped.
    """
    relabel = GoalRelabel(**kwargs) if relabel is None else relabel
    return flatten_relabelled(relabel.relabel_flat(td), relabel, with_observation=with_observation, keys=keys)


def flatten_relabelled(
    out: TensorDictBase,
    relabel: GoalRelabel,
    *,
    with_observation: bool = True,
    keys: Sequence[NestedKey] = (),
) -> TensorDictBase:
    """:class:`GoalRelabel`'s output (padded or flat) as ``(M,)`` samples (see :func:`relabel_trajectories`)."""
    obs_key, reward_key, return_key = relabel.out_keys
    state = [obs_key] if with_observation else list(relabel.in_keys)
    wanted = [*state, "action", return_key, ("next", reward_key), "step_count", *keys]
    present = [k for k in wanted if k in out.keys(True)]
    mask = out.get(relabel.mask_key, None)
    samples = out.select(*present)
    return samples[mask] if mask is not None else samples.reshape(-1)
