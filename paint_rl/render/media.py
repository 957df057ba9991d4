"""Canvas backends ("media") of the runtime painter.

A medium is a full-resolution canvas with three operations (the interface the MyPaint medium in
:mod:`paint_rl.render.mypaint` shares):

* ``draw(p0, p1, width, color, alpha)``: paint an ordered batch of strokes (``(N, 2)`` endpoints
  in pixels ``(row, col)``, ``(N,)`` widths, ``(N, 3)`` colours, scalar or ``(N,)`` opacity);
* ``read(r0, c0, r1, c1) -> (3, h, w)``: a region (clipped to the canvas), RGB in [0, 1];
* ``image() -> (3, H, W)``: the whole canvas;

plus ``shape`` ``(3, H, W)``. A medium may also offer ``read_windows(origins, h, w)`` (a batch of
equal-size regions, 0 outside the canvas); :func:`read_windows` falls back to ``read``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch
from torch import Tensor

from paint_rl.render.brushes import Brush, get_brush
from paint_rl.render.geometry import stroke_box
from paint_rl.render.raster import draw_strokes, render_strokes

__all__ = ["Medium", "TensorMedium", "crop_batch", "read_windows"]


@runtime_checkable
class Medium(Protocol):
    """What the painter needs from a canvas backend."""

    shape: tuple[int, int, int]

    def draw(self, p0: Tensor, p1: Tensor, width: Tensor, color: Tensor, alpha: Tensor | float = 1.0): ...

    def read(self, r0: int, c0: int, r1: int, c1: int) -> Tensor: ...

    def image(self) -> Tensor: ...


class TensorMedium:
    """The default medium: a ``(3, H, W)`` float tensor painted with :mod:`paint_rl.render.raster`.

    ``draw`` paints strokes whose bounding boxes are pairwise disjoint (the painter's batches) as
    one batched render over padded boxes; any other list is drawn stroke by stroke in order with
    :func:`~paint_rl.render.raster.draw_strokes`. Both give the same pixels.

    Args:
        height, width: canvas size.
        brush: brush name or instance.
        background: initial grey level (1 = white paper).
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
        self.canvas = torch.full((3, height, width), float(background), device=device)
        self.brush = get_brush(brush)
        self.height, self.width = height, width

    @property
    def shape(self) -> tuple[int, int, int]:
        return (3, self.height, self.width)

    @property
    def spec(self) -> str:
        """The :func:`make_medium` spec that rebuilds this medium (the brush name)."""
        return self.brush.name

    @torch.no_grad()
    def draw(self, p0: Tensor, p1: Tensor, width: Tensor, color: Tensor, alpha: Tensor | float = 1.0):
        n = p0.shape[0]
        if n == 0:
            return
        dev, dt = self.canvas.device, self.canvas.dtype
        p0, p1, width, color = (t.to(dev, dt) for t in (p0, p1, width, color))
        if isinstance(alpha, Tensor):
            alpha = alpha.to(dev, dt).expand(n)
        boxes = stroke_box(p0, p1, width, self.height, self.width, self.brush.margin(width))
        if n == 1 or not _disjoint(boxes):
            draw_strokes(self.canvas, p0, p1, width, color, alpha, brush=self.brush)
            return
        # One batched render over boxes padded to the largest; python slices (memory copies)
        # move the pixels in and out, much faster on CPU than advanced indexing.
        hs, ws = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
        hmax, wmax = int(hs.max().clamp_min(1)), int(ws.max().clamp_min(1))
        crops = torch.zeros((n, 3, hmax, wmax), device=dev, dtype=dt)
        spans = boxes.tolist()
        for k, (r0, c0, r1, c1) in enumerate(spans):
            crops[k, :, : r1 - r0, : c1 - c0] = self.canvas[:, r0:r1, c0:c1]
        out = render_strokes(crops, p0, p1, width, color, alpha, brush=self.brush, origin=boxes[:, :2].to(dt))
        for k, (r0, c0, r1, c1) in enumerate(spans):
            self.canvas[:, r0:r1, c0:c1] = out[k, :, : r1 - r0, : c1 - c0]

    def read(self, r0: int, c0: int, r1: int, c1: int) -> Tensor:
        r0, c0 = max(int(r0), 0), max(int(c0), 0)
        r1, c1 = min(int(r1), self.height), min(int(c1), self.width)
        return self.canvas[:, r0 : max(r0, r1), c0 : max(c0, c1)].clone()

    def read_windows(self, origins: Tensor, h: int, w: int) -> Tensor:
        """``(B, 3, h, w)`` regions with top-left corners ``origins`` (``(B, 2)`` int); pixels
        outside the canvas read 0."""
        return crop_batch(self.canvas, origins, h, w)

    def image(self) -> Tensor:
        return self.canvas.clone()

    def __repr__(self) -> str:
        return f"TensorMedium({self.height}x{self.width}, brush={self.brush!r}, device={self.canvas.device})"


def _disjoint(boxes: Tensor) -> bool:
    """Whether the ``(N, 4)`` boxes ``(r0, c0, r1, c1)`` are pairwise disjoint."""
    r0, c0, r1, c1 = boxes.unbind(1)
    overlap = (r0[:, None] < r1[None]) & (r0[None] < r1[:, None]) & (c0[:, None] < c1[None])
    overlap &= c0[None] < c1[:, None]
    overlap.fill_diagonal_(False)
    return not bool(overlap.any())


def crop_batch(image: Tensor, origins: Tensor, h: int, w: int) -> Tensor:
    """``(B, C, h, w)`` crops of ``image`` ``(C, H, W)`` with top-left corners ``origins``
    (``(B, 2)`` int, may lie partly outside); pixels outside the image are 0."""
    c, hh, ww = image.shape
    out = torch.empty((origins.shape[0], c, h, w), device=image.device, dtype=image.dtype)
    for k, (r, col) in enumerate(origins.tolist()):
        r0, c0 = max(r, 0), max(col, 0)
        r1, c1 = min(r + h, hh), min(col + w, ww)
        if r0 != r or c0 != col or r1 != r + h or c1 != col + w:
            out[k].zero_()  # only crops reaching outside the image need the zeros
        if r1 > r0 and c1 > c0:
            out[k, :, r0 - r : r1 - r, c0 - col : c1 - col] = image[:, r0:r1, c0:c1]
    return out


def read_windows(medium, origins: Tensor, h: int, w: int) -> Tensor:
    """Equal-size regions of any medium (pixels outside the canvas read 0): the medium's own
    ``read_windows`` if it has one, else one ``read`` per region."""
    fast = getattr(medium, "read_windows", None)
    if fast is not None:
        return fast(origins, h, w)
    out = torch.zeros((origins.shape[0], 3, h, w), device=origins.device)
    for k, (r, c) in enumerate(origins.tolist()):
        region = medium.read(r, c, r + h, c + w)
        top, left = max(0, -r), max(0, -c)
        out[k, :, top : top + region.shape[-2], left : left + region.shape[-1]] = region.to(out.device)
    return out


def make_medium(spec: str, height: int, width: int, **kwargs):
    """A medium from a spec: a tensor brush name, ``"mypaint"`` or ``"mypaint:<brush name>"``.

    Extra keyword arguments go to the medium's constructor.
    """
    if spec == "mypaint" or spec.startswith("mypaint:"):
        from paint_rl.render.mypaint import DEFAULT_BRUSH, MyPaintMedium

        name = spec.partition(":")[2] or DEFAULT_BRUSH
        return MyPaintMedium(height, width, brush=name, **kwargs)
    return TensorMedium(height, width, brush=spec, **kwargs)
