"""Stroke rendering as pure, batched tensor functions.

A stroke is a round-capped segment (a capsule) from ``p0`` to ``p1`` with a diameter ``width``, a
colour and an opacity. Coordinates are ``(row, col)`` in pixels, pixel ``(i, j)`` having its centre
at ``(i, j)``; the edge is anti-aliased over one pixel.

Two entry points share one coverage function:

* :func:`render_strokes` paints one stroke into each canvas of a batch (the env's training
  canvases, and the batched windows of the runtime painter);
* :func:`draw_strokes` paints an ordered list of strokes into one large canvas, touching only each
  stroke's bounding box (re-rendering a stroke list at full resolution).

The coverage shape is chosen by a *brush* (see :mod:`paint_rl.render.brushes`); the default is the
hard round brush of the paper.
"""

from __future__ import annotations

import torch
from torch import Tensor

from paint_rl.render.brushes import get_brush
from paint_rl.render.geometry import pixel_grid, stroke_box

__all__ = ["draw_strokes", "render_strokes"]


def render_strokes(
    canvas: Tensor,
    p0: Tensor,
    p1: Tensor,
    width: Tensor,
    color: Tensor,
    alpha: Tensor | float = 1.0,
    *,
    brush=None,
    origin: Tensor | None = None,
) -> Tensor:
    """Paint one stroke into each canvas of a batch; returns the new canvases.

    Args:
        canvas: ``(B, 3, H, W)`` in [0, 1].
        p0, p1: ``(B, 2)`` endpoints in pixels, ``(row, col)``.
        width: ``(B,)`` stroke diameters in pixels.
        color: ``(B, 3)`` RGB in [0, 1].
        alpha: scalar or ``(B,)`` opacity.
        brush: a :class:`paint_rl.render.brushes.Brush` or a registered name; the hard round brush when ``None``.
        origin: optional ``(B, 2)`` coordinates of each canvas's top-left pixel, for canvases that
            are windows of a larger image (endpoints are then in the large image's pixels).
    """
    brush = get_brush(brush)
    b, _, h, w = canvas.shape
    rows, cols = pixel_grid(h, w, origin, canvas.device, canvas.dtype)
    coverage = brush.coverage(p0, p1, width, rows, cols)
    return brush.composite(canvas, coverage, color, alpha)


@torch.no_grad()
def draw_strokes(
    canvas: Tensor,
    p0: Tensor,
    p1: Tensor,
    width: Tensor,
    color: Tensor,
    alpha: Tensor | float = 1.0,
    *,
    brush=None,
) -> Tensor:
    """Paint an ordered list of strokes into one canvas, in place, box by box.

    Only the pixels of each stroke's bounding box are read and written, so the cost is independent
    of the canvas size.

    Args:
        canvas: ``(3, H, W)`` in [0, 1], modified in place and returned.
        p0, p1: ``(N, 2)`` endpoints.
        width: ``(N,)`` diameters.
        color: ``(N, 3)`` colours.
        alpha: scalar or ``(N,)`` opacities.
        brush: a :class:`paint_rl.render.brushes.Brush` or a registered name; the hard round brush when ``None``.
    """
    brush = get_brush(brush)
    _, h, w = canvas.shape
    n = p0.shape[0]
    if n == 0:
        return canvas
    boxes = stroke_box(p0, p1, width, h, w, brush.margin(width)).tolist()
    alphas = alpha if isinstance(alpha, Tensor) else None
    for i, (r0, c0, r1, c1) in enumerate(boxes):
        if r1 <= r0 or c1 <= c0:
            continue
        window = canvas[:, r0:r1, c0:c1].unsqueeze(0)
        origin = torch.tensor([[r0, c0]], dtype=canvas.dtype, device=canvas.device)
        a = alphas[i : i + 1] if alphas is not None else alpha
        out = render_strokes(
            window,
            p0[i : i + 1],
            p1[i : i + 1],
            width[i : i + 1],
            color[i : i + 1],
            a,
            brush=brush,
            origin=origin,
        )
        canvas[:, r0:r1, c0:c1] = out[0]
    return canvas
