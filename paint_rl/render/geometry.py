"""Stroke geometry as pure tensor functions: the capsule's distance field, compositing and its
closed-form pixel sums, pixel grids, boxes.

Coordinates are ``(row, col)`` in pixels, pixel ``(i, j)`` having its centre at ``(i, j)``. The
brushes (:mod:`paint_rl.render.brushes`) build their coverage from these; the renderers
(:mod:`paint_rl.render.raster`) paint with the brushes.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "capsule_distance",
    "composite",
    "coverage_sums",
    "least_squares_colour",
    "loss_change",
    "pixel_grid",
    "pixel_terms",
    "stroke_box",
]


def capsule_distance(p0: Tensor, p1: Tensor, rows: Tensor, cols: Tensor) -> Tensor:
    """Distance from pixel centres to the segments ``p0 -> p1``.

    Args:
        p0: ``(B, 2)`` segment starts, ``(row, col)``.
        p1: ``(B, 2)`` segment ends.
        rows: ``(B, H, 1)`` or ``(1, H, 1)`` pixel row coordinates.
        cols: ``(B, 1, W)`` or ``(1, 1, W)`` pixel column coordinates.

    Returns:
        ``(B, H, W)`` Euclidean distances.
    """
    r0 = p0[:, 0, None, None]
    c0 = p0[:, 1, None, None]
    dr = (p1[:, 0] - p0[:, 0])[:, None, None]
    dc = (p1[:, 1] - p0[:, 1])[:, None, None]
    pr = rows - r0  # (B, H, 1)
    pc = cols - c0  # (B, 1, W)
    # A zero-length stroke is a dot: the projection parameter is 0.
    inv_seg2 = 1.0 / (dr * dr + dc * dc).clamp_min(1e-12)
    # In-place arithmetic on the (B, H, W) temporaries: this is the env's hot path. The division
    # by the squared length is folded into the small (B, H, 1) and (B, 1, 1) factors.
    t = torch.addcmul(pr * (dr * inv_seg2), pc, dc * inv_seg2).clamp_(0.0, 1.0)
    er = torch.addcmul(pr, t, dr, value=-1.0)
    ec = torch.addcmul(pc, t, dc, value=-1.0)
    return er.square_().addcmul_(ec, ec).sqrt_()


def composite(canvas: Tensor, coverage: Tensor, color: Tensor, alpha: Tensor | float) -> Tensor:
    """Paint ``color`` over ``canvas`` where ``coverage`` says, with opacity ``alpha``.

    Args:
        canvas: ``(B, 3, H, W)`` in [0, 1].
        coverage: ``(B, H, W)`` in [0, 1].
        color: ``(B, 3)`` in [0, 1].
        alpha: scalar or ``(B,)`` opacity in [0, 1].
    """
    a = coverage
    if isinstance(alpha, Tensor):
        a = a * alpha.reshape(-1, 1, 1)
    elif alpha != 1.0:
        a = a * alpha
    a = a.unsqueeze(1)
    return torch.lerp(canvas, color[:, :, None, None].expand_as(canvas), a)


def pixel_terms(x: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
    """Per-pixel terms of the closed form of a stroke's loss change under :func:`composite`
    (``x + a (c - x)`` against a target ``t``, a few pixel sums: ``paint_rl.envs.greedy``), pixels
    last: ``[d, d x]`` ``(n, 6, P)`` and ``[1, x, x^2]`` ``(n, 7, P)`` with ``d = x - t``, from
    canvases ``x`` and targets ``t`` ``(n, 3, ...)`` (flattened past the channels).

    Pixels last, each term's row is contiguous: the terms and the batched products of
    :func:`coverage_sums` together ran 1.7 to 2.3 times faster on CPU (MKL) than with the terms
    pixels first (``(n, P, 6)``), at the painters' and the training search's shapes
    (``bench/pixel_sums.py``); the sums agree to about 1e-6 of their size.
    """
    xs = x.flatten(2)
    d = xs - t.flatten(2)
    return torch.cat([d, d * xs], 1), torch.cat([torch.ones_like(xs[:, :1]), xs, xs * xs], 1)


def coverage_sums(a: Tensor, terms: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor]:
    """Sums over the pixels of the coverages ``a`` ``(n, k, P)`` times the :func:`pixel_terms`:
    ``sum a [d, d x]`` ``(n, k, 6)`` and ``sum a^2 [1, x, x^2]`` ``(n, k, 7)``."""
    first, second = terms
    return torch.bmm(a, first.transpose(1, 2)), torch.bmm(a * a, second.transpose(1, 2))


def least_squares_colour(p: Tensor, q: Tensor) -> Tensor:
    """The colour ``(n, k, 3)`` that lowers the loss most under each coverage, from its
    :func:`coverage_sums` ``p``, ``q``: ``sum a (t - x + a x) / sum a^2``, clamped to [0, 1]."""
    return ((q[..., 1:4] - p[..., :3]) / q[..., :1].clamp_min(1e-12)).clamp(0.0, 1.0)


def loss_change(p: Tensor, q: Tensor, colour: Tensor) -> Tensor:
    """The change ``(n, k)`` of the sum of squared errors when each coverage is painted in ``colour``
    ``(n, k, 3)``: the sum over pixels of ``(d + a (c - x))^2 - d^2``, expanded into the
    :func:`coverage_sums` ``p``, ``q``."""
    s_ad, s_adx = p[..., :3], p[..., 3:]
    s_a2, s_a2x, s_a2x2 = q[..., :1], q[..., 1:4], q[..., 4:]
    return (2 * colour * s_ad - 2 * s_adx + colour * colour * s_a2 - 2 * colour * s_a2x + s_a2x2).sum(-1)


def pixel_grid(h: int, w: int, origin: Tensor | None, device, dtype) -> tuple[Tensor, Tensor]:
    rows = torch.arange(h, device=device, dtype=dtype).view(1, h, 1)
    cols = torch.arange(w, device=device, dtype=dtype).view(1, 1, w)
    if origin is not None:
        rows = rows + origin[:, 0, None, None].to(dtype)
        cols = cols + origin[:, 1, None, None].to(dtype)
    return rows, cols


def stroke_box(p0: Tensor, p1: Tensor, width: Tensor, h: int, w: int, margin: Tensor | None = None) -> Tensor:
    """Integer bounding boxes ``(N, 4)`` = ``(r0, c0, r1, c1)`` (end exclusive), clipped to the canvas.

    ``margin`` is how far each stroke may paint beyond its segment (``Brush.margin(width)``); the
    round brush's ``width / 2 + 0.5`` when ``None``. Boxes are padded by one more pixel.
    """
    if margin is None:
        margin = width / 2 + 0.5
    pad = margin[:, None] + 1.0
    lo = torch.minimum(p0, p1) - pad
    hi = torch.maximum(p0, p1) + pad
    lo = lo.floor().clamp_min(0)
    hi_r = hi[:, 0].ceil().clamp(max=h)
    hi_c = hi[:, 1].ceil().clamp(max=w)
    return torch.stack([lo[:, 0], lo[:, 1], hi_r, hi_c], dim=1).long()
