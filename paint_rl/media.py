"""Canvas backends ("media"): the tensor medium.

A medium is a full-resolution canvas with ``draw(p0, p1, width, color, alpha)`` (an ordered batch
of strokes), ``read(r0, c0, r1, c1) -> (3, h, w)`` and ``image() -> (3, H, W)``, plus ``shape``.
:class:`paint_rl.mypaint.MyPaintMedium` implements the same interface with libmypaint.

This module holds the minimal tensor medium that the media work (``paint_rl.closed_loop``, the
MyPaint tests, the gallery and ``bench/media_speed.py``) needs; the runtime painter's branch adds a
fuller version (batched disjoint draws, ``read_windows``) with the same constructor.
"""

from __future__ import annotations

import torch
from torch import Tensor

from paint_rl.brushes import Brush, get_brush
from paint_rl.render import draw_strokes

__all__ = ["TensorMedium"]


class TensorMedium:
    """A ``(3, H, W)`` canvas tensor painted with a tensor brush.

    Args:
        height, width: canvas size in pixels.
        brush: a registered brush name or a :class:`~paint_rl.brushes.Brush`.
        background: the blank canvas's value (1.0 = white).
        device: torch device of the canvas.
    """

    def __init__(
        self,
        height: int,
        width: int,
        *,
        brush: str | Brush = "round",
        background: float = 1.0,
        device: torch.device | str = "cpu",
    ):
        self.height, self.width = int(height), int(width)
        self.brush = get_brush(brush)
        self.canvas = torch.full((3, self.height, self.width), float(background), device=device)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (3, self.height, self.width)

    def draw(self, p0: Tensor, p1: Tensor, width: Tensor, color: Tensor, alpha: Tensor | float = 1.0):
        """Paint an ordered batch of strokes (see :class:`paint_rl.mypaint.MyPaintMedium.draw`)."""
        dev, dt = self.canvas.device, self.canvas.dtype
        if isinstance(alpha, Tensor):
            alpha = alpha.to(dev, dt).expand(p0.shape[0])
        draw_strokes(
            self.canvas,
            torch.as_tensor(p0, device=dev, dtype=dt).reshape(-1, 2),
            torch.as_tensor(p1, device=dev, dtype=dt).reshape(-1, 2),
            torch.as_tensor(width, device=dev, dtype=dt).reshape(-1),
            torch.as_tensor(color, device=dev, dtype=dt).reshape(-1, 3),
            alpha,
            brush=self.brush,
        )

    def read(self, r0: int, c0: int, r1: int, c1: int) -> Tensor:
        """A copy of rows ``r0:r1``, columns ``c0:c1`` (clipped to the canvas)."""
        return self.canvas[:, max(r0, 0) : r1, max(c0, 0) : c1].clone()

    def image(self) -> Tensor:
        return self.canvas.clone()

    def __repr__(self) -> str:
        return f"TensorMedium({self.height}x{self.width}, brush={self.brush!r})"
