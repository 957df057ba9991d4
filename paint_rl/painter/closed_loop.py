"""A closed-loop greedy painter that works on any medium (see :func:`paint_rl.render.media.make_medium`).

:func:`greedy_paint` is a deliberately simple closed loop used by the tests, the gallery in
``docs/media.md`` and the benchmark: at every step it *observes the medium's own canvas* (read
back), proposes candidate strokes where the error is large, scores them with the tensor renderer
as a proxy, and paints the best one with the medium.
"""

from __future__ import annotations

import logging
import math

import torch
from torch import Tensor

from paint_rl.envs.sim import l2_loss
from paint_rl.render.brushes import Brush, get_brush
from paint_rl.render.media import TensorMedium
from paint_rl.render.raster import render_strokes

log = logging.getLogger(__name__)

__all__ = ["greedy_paint"]


def _candidate_strokes(error: Tensor, k: int, width_max: float, width_min: float, max_length: float, g):
    """``k`` strokes centred on pixels drawn in proportion to the error, random direction and size."""
    h, w = error.shape
    flat = error.flatten() + 1e-8
    idx = torch.multinomial(flat, k, replacement=True, generator=g)
    centre = torch.stack([idx // w, idx % w], dim=1).to(error.dtype)
    angle = torch.rand(k, generator=g) * math.pi
    half = torch.rand(k, generator=g) * max_length / 2
    direction = torch.stack([torch.sin(angle), torch.cos(angle)], dim=1)
    p0 = centre - half[:, None] * direction
    p1 = centre + half[:, None] * direction
    # Log-uniform diameters: as many thin candidates as thick ones.
    width = torch.exp(math.log(width_min) + torch.rand(k, generator=g) * math.log(width_max / width_min))
    return p0, p1, width


@torch.no_grad()
def greedy_paint(
    medium,
    target: Tensor,
    n_strokes: int,
    *,
    candidates: int = 48,
    proxy: str | Brush | None = None,
    width_range: tuple[float, float] | None = None,
    max_length: float | None = None,
    alpha: float = 1.0,
    seed: int = 0,
) -> list[float]:
    """Paint ``target`` on ``medium`` in closed loop; returns the L2 loss (Eq. 3) after each step.

    Each step reads the medium's canvas back, draws ``candidates`` strokes centred on pixels
    sampled in proportion to the current squared error (random direction, length up to
    ``max_length``, log-uniform diameter whose upper bound shrinks from coarse to fine over the
    run), renders all of them at once with :func:`~paint_rl.render.raster.render_strokes` and the
    ``proxy`` brush in black and in white, which gives each candidate its least-squares colour in
    closed form (the built-in composites are affine in the colour), and paints the best with
    ``medium.draw`` if the proxy says it lowers the loss. The proxy is the medium's
    own brush for a :class:`TensorMedium` (exact) and the hard round brush otherwise (MyPaint's
    brushes are only approximated by it, which is why the loss is always measured on the
    read-back canvas).

    Args:
        medium: any medium (module docstring).
        target: ``(3, H, W)`` in [0, 1], the medium's size.
        n_strokes: steps (each paints at most one stroke).
        candidates: candidate strokes per step.
        proxy: brush used to score candidates (see above).
        width_range: ``(w_min, w_max)`` diameters; default ``(1.5, H / 6)``.
        max_length: longest candidate stroke; default ``H / 4``.
        alpha: opacity of every stroke.
        seed: seed of the candidates' ``torch.Generator``.

    Returns:
        ``n_strokes + 1`` losses; the first is the blank (initial) canvas's.
    """
    target = target.float().cpu()
    _, h, w = target.shape
    if n_strokes < 0 or candidates < 1:
        raise ValueError(f"need n_strokes >= 0 and candidates >= 1, got {n_strokes}, {candidates}")
    if proxy is None:
        proxy = medium.brush if isinstance(medium, TensorMedium) else "round"
    proxy = get_brush(proxy)
    w_min, w_max = width_range or (1.5, max(h, w) / 6)
    max_length = max(h, w) / 4 if max_length is None else float(max_length)
    g = torch.Generator().manual_seed(seed)
    canvas = medium.image().float().cpu()
    losses = [float(l2_loss(canvas[None], target[None]))]
    for step in range(n_strokes):
        error = (canvas - target).square().sum(0)
        width_top = w_max + (w_min * 2 - w_max) * step / max(n_strokes - 1, 1)
        p0, p1, width = _candidate_strokes(
            error, candidates, max(width_top, w_min * 1.01), w_min, max_length, g
        )
        # Every built-in composite is affine in the colour (out = A + B c per pixel), so rendering
        # with black and with white gives the best colour of each candidate in closed form.
        batch = canvas.expand(candidates, -1, -1, -1)
        black = torch.zeros(candidates, 3)
        lo = render_strokes(batch, p0, p1, width, black, alpha, brush=proxy)
        slope = render_strokes(batch, p0, p1, width, black + 1.0, alpha, brush=proxy) - lo
        gap = target - lo
        color = (slope * gap).sum((2, 3)) / slope.square().sum((2, 3)).clamp_min(1e-8)
        color = color.clamp_(0.0, 1.0)
        trial = lo + slope * color[:, :, None, None]
        scores = l2_loss(trial, target.expand_as(trial))[:, 0]
        best = int(scores.argmin())
        if scores[best] < losses[-1]:
            s = slice(best, best + 1)
            medium.draw(p0[s], p1[s], width[s], color[s], alpha)
            canvas = medium.image().float().cpu()
        losses.append(float(l2_loss(canvas[None], target[None])))
    log.debug("greedy_paint: loss %.5f -> %.5f in %d steps", losses[0], losses[-1], n_strokes)
    return losses
