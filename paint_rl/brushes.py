"""Brushes: the shape of a stroke's coverage and how it is composited.

Every brush is a batched tensor function of the same stroke parameters (endpoints, width, colour,
alpha), so a brush chosen by name works in the env (training) and in the painter alike.
"""

from __future__ import annotations

from torch import Tensor

from paint_rl.render import capsule_distance, composite

__all__ = ["Brush", "RoundBrush", "get_brush", "register_brush", "BRUSHES"]


class Brush:
    """Base class: subclasses override :meth:`coverage` and, if needed, :meth:`composite`."""

    name = "base"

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


BRUSHES: dict[str, type[Brush]] = {}


def register_brush(cls: type[Brush]) -> type[Brush]:
    """Class decorator adding a brush to the registry under ``cls.name``."""
    BRUSHES[cls.name] = cls
    return cls


register_brush(RoundBrush)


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
