"""The observation ``Obs(s, s*)``: the one place that turns canvas, target and brush into pixels.

The policy sees four ``size x size`` views (docs/design.md, section 2): an egocentric crop of the canvas and
of the target centred on the brush (zero outside the canvas), and global views of both (the whole
canvas resized). Two layouts carry the same pixels:

* ``"stacked"`` (default): the four views as 12 channels, ``(12, size, size)``;
* ``"tiled"`` (the paper's): a 2 x 2 grid, ``(3, 2 * size, 2 * size)``, with the crops on the
  top row (canvas, target) and the global views below.

The env's observation transform, the relabel transform and the runtime painter all call
:func:`build_observation`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = [
    "LAYOUTS",
    "build_observation",
    "crop_windows",
    "global_view",
    "observation_shape",
    "stacked_to_tiled",
]

LAYOUTS = ("stacked", "tiled")


def observation_shape(layout: str = "stacked", size: int = 41) -> tuple[int, int, int]:
    """Shape of one observation for ``layout`` and view ``size``."""
    if layout == "stacked":
        return (12, size, size)
    if layout == "tiled":
        return (3, 2 * size, 2 * size)
    raise ValueError(f"unknown observation layout {layout!r}; choose one of {LAYOUTS}")


_OFFSETS: dict[tuple, tuple[Tensor, Tensor]] = {}


def _offsets(size: int, h: int, w: int, device: torch.device, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """Normalised x and y of a window's pixel centres when it is centred on pixel ``(0, 0)``; cached."""
    key = (size, h, w, device, dtype)
    cached = _OFFSETS.get(key)
    if cached is None:
        offs = torch.arange(size, device=device, dtype=dtype) - size // 2
        cached = ((2.0 * offs + 1.0) / w - 1.0, (2.0 * offs + 1.0) / h - 1.0)
        if len(_OFFSETS) > 64:  # a guard for callers cycling through many image sizes
            _OFFSETS.clear()
        _OFFSETS[key] = cached
    return cached


def _window_grid(centers: Tensor, size: int, h: int, w: int, dtype: torch.dtype) -> Tensor:
    """``grid_sample`` grid ``(B, size, size, 2)`` hitting the pixel centres of each window."""
    base_x, base_y = _offsets(size, h, w, centers.device, dtype)
    # grid_sample's last axis is (x, y) = (col, row), normalised to [-1, 1]. Each component is a
    # (B, size) line broadcast into its half of the grid: one broadcast add of (size, size, 2)
    # and (B, 1, 1, 2) onto the interleaved result was 2x slower.
    ctr = centers.round().to(dtype)
    grid = torch.empty((centers.shape[0], size, size, 2), device=centers.device, dtype=dtype)
    grid[..., 0] = (base_x[None, :] + ctr[:, 1:2] * (2.0 / w))[:, None, :]
    grid[..., 1] = (base_y[None, :] + ctr[:, 0:1] * (2.0 / h))[:, :, None]
    return grid


def crop_windows(images: Tensor, centers: Tensor, size: int = 41, pad_value: float = 0.0) -> Tensor:
    """Egocentric ``size x size`` crops of ``images`` centred on ``centers``.

    Pixels outside the image read ``pad_value``. Implemented as a nearest-neighbour
    ``grid_sample`` at exact pixel centres, which is several times faster on CPU than gathering
    from a padded copy.

    Args:
        images: ``(B, C, H, W)``.
        centers: ``(B, 2)`` ``(row, col)`` pixel coordinates, rounded to the nearest pixel.
        size: window side (odd, so that the centre pixel is the brush's).
        pad_value: value of pixels outside the image.
    """
    h, w = images.shape[-2:]
    grid = _window_grid(centers, size, h, w, images.dtype)
    return _sample(images, grid, pad_value)


def _sample(images: Tensor, grid: Tensor, pad_value: float = 0.0) -> Tensor:
    if pad_value == 0.0:
        return F.grid_sample(images, grid, mode="nearest", padding_mode="zeros", align_corners=False)
    out = F.grid_sample(images - pad_value, grid, mode="nearest", padding_mode="zeros", align_corners=False)
    return out + pad_value


def _gather_windows(images: Tensor, centers: Tensor, size: int) -> Tensor:
    """:func:`crop_windows` (zero padding) as index gathers: the formulation torch.compile fuses."""
    b, c, h, w = images.shape
    steps = torch.arange(size, device=images.device) - size // 2
    ctr = centers.round().long()
    rows, cols = ctr[:, 0:1] + steps, ctr[:, 1:2] + steps  # (B, size) each
    inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
    index = rows.clamp(0, h - 1)[:, :, None] * w + cols.clamp(0, w - 1)[:, None, :]
    flat = torch.gather(images.reshape(b, c, h * w), 2, index.reshape(b, 1, -1).expand(b, c, size * size))
    return flat.view(b, c, size, size) * inside[:, None].to(images.dtype)


def global_view(images: Tensor, size: int = 41) -> Tensor:
    """``images`` resized to ``size x size`` (area-averaged when shrinking)."""
    h, w = images.shape[-2:]
    if h == size and w == size:
        return images
    if h >= size and w >= size:
        return F.adaptive_avg_pool2d(images, size)
    return F.interpolate(images, size=(size, size), mode="bilinear", align_corners=False)


def build_observation(
    canvas: Tensor,
    target: Tensor,
    position: Tensor,
    *,
    size: int = 41,
    layout: str = "stacked",
) -> Tensor:
    """``Obs(s, s*)`` for a batch: ``(B, *observation_shape(layout, size))``.

    Args:
        canvas: ``(B, 3, H, W)`` current canvases.
        target: ``(B, 3, H, W)`` references (goals).
        position: ``(B, 2)`` brush positions in pixels.
        size: view side.
        layout: ``"stacked"`` or ``"tiled"``.
    """
    observation_shape(layout, size)  # validates the layout
    if torch.compiler.is_compiling():
        # Under torch.compile (make_env(compile=True)) the crops are index gathers, which the
        # compiler fuses with the concatenation below into one pass; eagerly, grid_sample is faster.
        crops = (_gather_windows(canvas, position, size), _gather_windows(target, position, size))
    else:
        grid = _window_grid(position, size, *canvas.shape[-2:], canvas.dtype)
        crops = (_sample(canvas, grid), _sample(target, grid))
    views = (*crops, global_view(canvas, size), global_view(target, size))
    # One concatenation writes the output in a single pass (measured faster on CPU than filling
    # the channel slices of a preallocated tensor one by one).
    if layout == "stacked":
        return torch.cat(views, dim=1)
    top = torch.cat(views[:2], dim=3)
    bottom = torch.cat(views[2:], dim=3)
    return torch.cat([top, bottom], dim=2)


def stacked_to_tiled(obs: Tensor) -> Tensor:
    """Rearrange ``(B, 12, s, s)`` stacked observations into ``(B, 3, 2s, 2s)`` tiles."""
    top = torch.cat([obs[:, 0:3], obs[:, 3:6]], dim=3)
    bottom = torch.cat([obs[:, 6:9], obs[:, 9:12]], dim=3)
    return torch.cat([top, bottom], dim=2)
