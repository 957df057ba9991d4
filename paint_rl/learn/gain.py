"""Gain ascent: push the policy's own stroke uphill on its exact one-step gain.

Cloning the searched stroke (:class:`~paint_rl.learn.search_bc.SearchCloneLoss`) fits a Gaussian to
targets that jump between several good strokes, and its mean can land between them, where the stroke
gains little or raises the loss. On the benchmarks a stroke that raises the loss ends the episode
(the critic condition), so the deterministic policy's score is set by its few losing strokes.

The round brush's stroke is differentiable in the action: its coverage is
``clamp(width / 2 + 0.5 - d, 0, 1)`` with ``d`` the distance to the segment, so the one-pixel
anti-aliased rim carries gradients for the end point and the width, and the colour enters the
composite linearly. :func:`stroke_gain` is that gain, equal to the env's (and to
:func:`~paint_rl.learn.search_bc.score_actions` in the stroke's own colour), with autograd through
every input. :class:`GainAscentLoss` maximises it for the actor's deterministic stroke, as a reward
(the fraction of the episode's initial loss removed, what the benchmarks sum), optionally with an
extra penalty on strokes that lose.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import LossModule

from paint_rl.envs.sim import MIN_INITIAL_LOSS, ActionDecoder
from paint_rl.render.brushes import Brush, RoundBrush, get_brush
from paint_rl.render.geometry import composite

__all__ = ["GAIN_SCALES", "GainAscentLoss", "stroke_gain"]

#: What a stroke's gain is divided by in :class:`GainAscentLoss` (``scale``).
GAIN_SCALES = ("initial", "current", "search")


def stroke_gain(
    canvas: Tensor,
    target: Tensor,
    position: Tensor,
    action: Tensor,
    decoder: ActionDecoder,
    *,
    alpha: float = 1.0,
) -> Tensor:
    """The decrease ``(B,)`` of the L2 loss (mean over channels and pixels) when the round brush
    paints ``action`` ``(B, 6)`` from ``position`` ``(B, 2)`` on ``canvas`` (``(B, 3, S, S)``), in the
    action's own colour; differentiable in ``action`` (and in the images)."""
    p0, p1, width, color = decoder(position, action, extent=canvas.shape[-1])
    h, w = canvas.shape[-2:]
    rows = torch.arange(h, device=canvas.device, dtype=canvas.dtype).view(1, h, 1)
    cols = torch.arange(w, device=canvas.device, dtype=canvas.dtype).view(1, 1, w)
    dr = (p1[:, 0] - p0[:, 0])[:, None, None]
    dc = (p1[:, 1] - p0[:, 1])[:, None, None]
    pr = rows - p0[:, 0, None, None]
    pc = cols - p0[:, 1, None, None]
    t = ((pr * dr + pc * dc) / (dr * dr + dc * dc).clamp_min(1e-12)).clamp(0.0, 1.0)
    # geometry.capsule_distance and RoundBrush.coverage, out of place (they work in place for
    # speed, which autograd cannot go through); a small floor under the square root keeps its
    # gradient finite on the segment itself
    dist = ((pr - t * dr).square() + (pc - t * dc).square() + 1e-8).sqrt()
    cover = (width[:, None, None] / 2 + 0.5 - dist).clamp(0.0, 1.0)
    new = composite(canvas, cover, color, alpha)
    # sim.l2_loss squares in place, which autograd cannot go through: the same mean, out of place
    return (canvas - target).square().mean((1, 2, 3)) - (new - target).square().mean((1, 2, 3))


class GainAscentLoss(LossModule):
    """``loss_gain = -weight * mean(r - hinge * relu(margin - r))`` of the actor's deterministic stroke.

    ``r`` is the stroke's reward, :func:`stroke_gain` over the state's ``initial_loss`` (floored at
    the env's ``MIN_INITIAL_LOSS``). Reads ``observation``, ``canvas``, ``target``, ``position`` and
    ``initial_loss`` (and ``search_gain`` for ``scale="search"``); writes ``loss_gain`` and
    ``lose_share`` (the share of the batch's strokes that raise the loss, detached).

    Divided by the initial loss, the late strokes of an episode weigh little: their gains are
    a thousandth of the first strokes', and so are their gradients, though a late stroke that
    loses ends a benchmark episode as surely as an early one. ``scale`` chooses the divisor:
    ``"initial"`` (the reward the benchmarks sum), ``"current"`` (the canvas's loss before the
    stroke: the share of the remaining error removed) or ``"search"`` (the searched stroke's gain
    on the same state, floored at ``1e-3`` of the initial loss: the share of what the search found).

    Args:
        actor_network: the ProbabilisticActor; its deterministic action is differentiated.
        decoder: the env's action decoder.
        brush: the env's brush: only the round brush, whose coverage this loss reproduces.
        alpha: the env's stroke opacity.
        weight: multiplies the loss.
        hinge: the extra weight of losing strokes (0: the plain mean reward).
        margin: the reward under which a stroke counts as losing for the hinge (0: strokes that
            raise the loss; a small positive margin also pushes up strokes that gain almost nothing,
            whose sign is a coin flip).
        scale: the reward's divisor, one of :data:`GAIN_SCALES` (above).
    """

    out_keys = ["loss_gain", "lose_share"]

    def __init__(
        self,
        actor_network,
        decoder: ActionDecoder,
        *,
        brush: Brush | str | None = None,
        alpha: float = 1.0,
        weight: float = 1.0,
        hinge: float = 0.0,
        margin: float = 0.0,
        scale: str = "initial",
    ):
        super().__init__()
        if type(get_brush(brush)) is not RoundBrush:
            raise ValueError(f"gain ascent needs the round brush (a differentiable coverage), got {brush!r}")
        if hinge < 0:
            raise ValueError(f"hinge must be >= 0, got {hinge}")
        if margin < 0:
            raise ValueError(f"margin must be >= 0, got {margin}")
        if scale not in GAIN_SCALES:
            raise ValueError(f"scale must be one of {GAIN_SCALES}, got {scale!r}")
        self.margin, self.scale = float(margin), scale
        self.actor = actor_network
        self.decoder, self.alpha = decoder, float(alpha)
        self.weight, self.hinge = float(weight), float(hinge)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get("observation")
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            action = self.actor(TensorDict({"observation": obs}, batch_size=obs.shape[:1]))["action"]
        return self.of_action(action, tensordict)

    def of_action(self, action: Tensor, tensordict: TensorDictBase) -> TensorDictBase:
        """``loss_gain`` and ``lose_share`` of a given deterministic ``action`` ``(B, 6)`` (e.g. from an
        actor pass another loss has already made) on the states of ``tensordict``."""
        gain = stroke_gain(
            tensordict.get("canvas"),
            tensordict.get("target"),
            tensordict.get("position"),
            action,
            self.decoder,
            alpha=self.alpha,
        )
        initial = tensordict.get("initial_loss").reshape(-1).clamp_min(MIN_INITIAL_LOSS)
        if self.scale == "current":
            canvas, target = tensordict.get("canvas"), tensordict.get("target")
            divisor = (canvas - target).square().mean((1, 2, 3)).clamp_min(MIN_INITIAL_LOSS)
        elif self.scale == "search":
            divisor = torch.maximum(tensordict.get("search_gain").reshape(-1), 1e-3 * initial)
        else:
            divisor = initial
        reward = gain / divisor
        objective = reward.mean() - self.hinge * torch.relu(self.margin - reward).mean()
        return TensorDict(
            {"loss_gain": -self.weight * objective, "lose_share": (gain < 0).float().mean().detach()}
        )
