"""Brushes: the shape of a stroke's coverage and how it is composited.

Every brush is a batched tensor function of the same stroke parameters (endpoints, width, colour,
alpha), so a brush chosen by name works in the env (training) and in the painter alike.

Built in (see ``docs/media.md`` for pictures):

* ``"round"``: the paper's hard round brush (the default);
* ``"soft"``: a round brush whose opacity falls off smoothly towards the edge;
* ``"watercolor"``: a translucent glaze with darker, irregular edges and pigment granulation,
  mixed multiplicatively (layers darken, as pigments do);
* ``"bristle"``: an opaque, oil-like brush whose bristles leave streaks along the stroke and run
  dry at different points.

Brushes are deterministic functions of the stroke parameters and the pixel coordinates: texture
comes from a fixed integer hash of lattice points in the stroke's own frame, seeded by the stroke's
endpoints, never from global random state. So painting a batch equals painting its strokes one by
one, a window of a large canvas equals the same pixels of the whole canvas, and re-rendering a
stroke list reproduces the image.
"""

from __future__ import annotations

import torch
from torch import Tensor

from paint_rl.render.geometry import capsule_distance, composite

__all__ = [
    "BRUSHES",
    "BristleBrush",
    "Brush",
    "RoundBrush",
    "SoftBrush",
    "WatercolorBrush",
    "get_brush",
    "register_brush",
]


class Brush:
    """Base class: subclasses override :meth:`coverage` and, if needed, :meth:`composite` and :meth:`margin`."""

    name = "base"

    def margin(self, width: Tensor) -> Tensor:
        """How far from its segment a stroke of diameter ``width`` may paint, in pixels.

        :func:`paint_rl.render.geometry.stroke_box` pads bounding boxes by this (plus one pixel), so a brush
        whose footprint is wider than the anti-aliased capsule must override it.
        """
        return width / 2 + 0.5

    def coverage(self, p0: Tensor, p1: Tensor, width: Tensor, rows: Tensor, cols: Tensor) -> Tensor:
        """``(B, H, W)`` coverage in [0, 1] of the strokes over the pixel grid ``rows x cols``."""
        raise NotImplementedError

    def composite(self, canvas: Tensor, coverage: Tensor, color: Tensor, alpha) -> Tensor:
        """Paint ``color`` with ``coverage`` over ``canvas`` (``(B, 3, H, W)``)."""
        return composite(canvas, coverage, color, alpha)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class RoundBrush(Brush):
    """The paper's hard round brush: an opaque capsule with a one-pixel anti-aliased edge."""

    name = "round"

    def coverage(self, p0, p1, width, rows, cols):
        d = capsule_distance(p0, p1, rows, cols)
        radius = (width / 2).reshape(-1, 1, 1)
        return d.neg_().add_(radius + 0.5).clamp_(0.0, 1.0)


def _stroke_frame(p0: Tensor, p1: Tensor, rows: Tensor, cols: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Pixel coordinates in each stroke's frame: ``u`` along ``p0 -> p1`` from ``p0``, ``v`` across.

    Returns ``(u, v, length)``: ``(B, H, W)``, ``(B, H, W)`` and ``(B, 1, 1)``. A zero-length
    stroke (a dot) uses the column axis as its direction.
    """
    d = (p1 - p0).to(rows.dtype)
    length = torch.linalg.vector_norm(d, dim=1)
    dot = length < 1e-6
    dr = torch.where(dot, 0.0, d[:, 0] / length.clamp_min(1e-6))[:, None, None]
    dc = torch.where(dot, 1.0, d[:, 1] / length.clamp_min(1e-6))[:, None, None]
    pr = rows - p0[:, 0, None, None]
    pc = cols - p0[:, 1, None, None]
    u = pr * dr + pc * dc
    v = pc * dr - pr * dc
    return u, v, length[:, None, None]


_A, _B = 374761393, 668265263  # lattice multipliers of the hash (odd, below 2**31)


def _mix(x: Tensor, dtype: torch.dtype) -> Tensor:
    """Scramble int32 lattice keys into uniform values in [0, 1) (wrapping multiplies, xor-shifts)."""
    x = (x ^ (x >> 15)) * 1274126177
    x = (x ^ (x >> 13)) * 1103515245
    x = x ^ (x >> 16)
    return (x & 0xFFFFFF).to(dtype) * (1.0 / (1 << 24))


def _value_noise(x: Tensor, y: Tensor, seed: Tensor) -> Tensor:
    """Smooth 2-D value noise in [0, 1): hashed lattice values, interpolated with a smoothstep.

    int32 keeps the hash cheap; ``seed`` is an int32 tensor broadcastable to ``x``.
    """
    x0, y0 = x.floor(), y.floor()
    tx, ty = x - x0, y - y0
    tx = tx * tx * (3 - 2 * tx)
    ty = ty * ty * (3 - 2 * ty)
    # The key is linear in the lattice point, so the four corners share one multiply-add.
    key = x0.to(torch.int32) * _A + y0.to(torch.int32) * _B + seed
    dt = x.dtype
    top = torch.lerp(_mix(key, dt), _mix(key + _A, dt), tx)
    bottom = torch.lerp(_mix(key + _B, dt), _mix(key + (_A + _B), dt), tx)
    return torch.lerp(top, bottom, ty)


def _value_noise_1d(x: Tensor, seed: Tensor) -> Tensor:
    """Smooth 1-D value noise in [0, 1)."""
    x0 = x.floor()
    t = x - x0
    t = t * t * (3 - 2 * t)
    key = x0.to(torch.int32) * _A + seed
    return torch.lerp(_mix(key, x.dtype), _mix(key + _A, x.dtype), t)


def _stroke_seed(p0: Tensor, p1: Tensor) -> Tensor:
    """``(B, 1, 1)`` int32 seed of each stroke, from its endpoints quantised to 1/8 px."""
    q = (torch.cat([p0, p1], dim=1) * 8).round().to(torch.int64)
    seed = q[:, 0] * 73856093 ^ q[:, 1] * 19349663 ^ q[:, 2] * 83492791 ^ q[:, 3] * 50331653
    return (seed & 0x7FFFFFFF).to(torch.int32)[:, None, None]


def _smoothstep(edge0, edge1, x: Tensor) -> Tensor:
    t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0)
    return t * t * (3 - 2 * t)


class SoftBrush(Brush):
    """A round brush with a smooth falloff: opaque inside ``hardness`` of the radius, fading to zero at the edge.

    Args:
        hardness: fraction of the radius painted at full opacity, in [0, 1).
    """

    name = "soft"

    def __init__(self, hardness: float = 0.3):
        if not 0.0 <= hardness < 1.0:
            raise ValueError(f"hardness must lie in [0, 1), got {hardness}")
        self.hardness = float(hardness)

    def coverage(self, p0, p1, width, rows, cols):
        d = capsule_distance(p0, p1, rows, cols)
        outer = (width / 2 + 0.5).reshape(-1, 1, 1)
        return 1.0 - _smoothstep(self.hardness * outer, outer, d)

    def __repr__(self) -> str:
        return f"SoftBrush(hardness={self.hardness})"


class WatercolorBrush(Brush):
    """A translucent, watercolour-like wash.

    Pigment is thin inside the stroke (``density``) and pools at the edge (``rim``), the edge
    wobbles by up to ``wobble`` of the radius (low-frequency noise in the stroke's frame), and a
    fine granulation modulates the density. The wash is mixed multiplicatively,
    ``canvas * (1 - a * (1 - color))``: it can only darken, and overlapping washes deepen.

    Args:
        density: opacity of the stroke's interior, in (0, 1].
        rim: opacity at the edge, in [density, 1].
        wobble: edge displacement as a fraction of the radius, in [0, 1).
    """

    name = "watercolor"

    def __init__(self, density: float = 0.5, rim: float = 0.8, wobble: float = 0.2):
        if not 0.0 < density <= rim <= 1.0:
            raise ValueError(f"need 0 < density <= rim <= 1, got density={density}, rim={rim}")
        if not 0.0 <= wobble < 1.0:
            raise ValueError(f"wobble must lie in [0, 1), got {wobble}")
        self.density, self.rim, self.wobble = float(density), float(rim), float(wobble)

    def margin(self, width):
        return width / 2 * (1 + self.wobble) + 0.5

    def coverage(self, p0, p1, width, rows, cols):
        d = capsule_distance(p0, p1, rows, cols)
        radius = (width / 2).reshape(-1, 1, 1)
        u, v, _ = _stroke_frame(p0, p1, rows, cols)
        seed = _stroke_seed(p0, p1)
        cell = (radius * 0.8).clamp_min(2.0)
        # Noise in [-1, 1) moves the edge in and out; the shape reaches at most (1 + wobble) * radius.
        edge = radius * (1 + self.wobble * (2 * _value_noise(u / cell, v / cell, seed) - 1))
        inside = (edge + 0.5 - d).clamp(0.0, 1.0)
        rel = (d / edge.clamp_min(0.5)).clamp(0.0, 1.0)
        pigment = self.density + (self.rim - self.density) * rel.pow(6)
        grain = 0.8 + 0.2 * _value_noise(u / 1.5, v / 1.5, seed + 1)
        return inside * pigment * grain

    def composite(self, canvas, coverage, color, alpha):
        return _glaze(canvas, coverage, color, alpha)

    def __repr__(self) -> str:
        return f"WatercolorBrush(density={self.density}, rim={self.rim}, wobble={self.wobble})"


def _glaze(canvas: Tensor, coverage: Tensor, color: Tensor, alpha) -> Tensor:
    """Multiplicative mixing: ``canvas * (1 - a * (1 - color))`` with ``a = coverage * alpha``."""
    a = coverage
    if isinstance(alpha, Tensor):
        a = a * alpha.reshape(-1, 1, 1)
    elif alpha != 1.0:
        a = a * alpha
    absorb = a.unsqueeze(1) * (1.0 - color[:, :, None, None])
    return canvas * (1.0 - absorb)


class BristleBrush(Brush):
    """An opaque, oil-like bristle brush.

    Across the stroke, bristles (about ``spacing`` pixels apart, at least ``min_bristles``) carry
    different amounts of paint, leaving streaks along the stroke; each bristle runs dry somewhere
    in the stroke's last ``dry`` fraction, so strokes end ragged. The edge is the round brush's.

    Args:
        spacing: distance between bristles in pixels.
        min_bristles: bristles across the narrowest stroke.
        dry: fraction of the stroke over which bristles run out, in [0, 1].
    """

    name = "bristle"

    def __init__(self, spacing: float = 1.5, min_bristles: int = 4, dry: float = 0.3):
        if spacing <= 0 or min_bristles < 1 or not 0.0 <= dry <= 1.0:
            raise ValueError(
                f"need spacing > 0, min_bristles >= 1, 0 <= dry <= 1; got {spacing}, {min_bristles}, {dry}"
            )
        self.spacing, self.min_bristles, self.dry = float(spacing), int(min_bristles), float(dry)

    def coverage(self, p0, p1, width, rows, cols):
        d = capsule_distance(p0, p1, rows, cols)
        radius = (width / 2).reshape(-1, 1, 1)
        outline = (radius + 0.5 - d).clamp(0.0, 1.0)
        u, v, length = _stroke_frame(p0, p1, rows, cols)
        seed = _stroke_seed(p0, p1)
        step = torch.minimum(torch.full_like(radius, self.spacing), 2 * radius / self.min_bristles).clamp_min(
            0.25
        )
        across = v / step
        # Paint load per bristle (smooth across, so streaks are soft-edged) with a slow drift along.
        load = _value_noise(across, u / (4 * radius.clamp_min(1.0)), seed)
        streak = 0.45 + 0.55 * load.sqrt()
        # Where each bristle runs dry: a per-bristle point in the last `dry` of the path (caps included).
        dry_at = 1.0 - self.dry * _value_noise_1d(across, seed + 7)
        span = length + 2 * radius
        t = (u + radius) / span.clamp_min(1e-3)
        fade = ((dry_at - t) * span / (0.5 * radius + 1.0)).clamp(0.0, 1.0)
        return outline * streak * fade

    def __repr__(self) -> str:
        return f"BristleBrush(spacing={self.spacing}, min_bristles={self.min_bristles}, dry={self.dry})"


BRUSHES: dict[str, type[Brush]] = {}


def register_brush(cls: type[Brush]) -> type[Brush]:
    """Class decorator adding a brush to the registry under ``cls.name``."""
    BRUSHES[cls.name] = cls
    return cls


for _cls in (RoundBrush, SoftBrush, WatercolorBrush, BristleBrush):
    register_brush(_cls)


def get_brush(brush: str | Brush | None = "round") -> Brush:
    """A brush instance from a name (``"round"``...) or an instance (returned as is)."""
    if brush is None:
        brush = "round"
    if isinstance(brush, Brush):
        return brush
    try:
        return BRUSHES[brush]()
    except KeyError:
        raise ValueError(f"unknown brush {brush!r}; known brushes: {sorted(BRUSHES)}") from None
