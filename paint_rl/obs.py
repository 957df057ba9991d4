"""The observation ``Obs(s, s*)``: the one place that turns canvas, target and brush into pixels.

The policy sees four ``size x size`` views (DESIGN section 2): an egocentric crop of the canvas and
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


_BASE_GRIDS: dict[tuple, Tensor] = {}


def _base_grid(size: int, h: int, w: int, device: torch.device, dtype: torch.dtype) -> Tensor:
    """``(size, size, 2)`` grid of a window centred on pixel ``(0, 0)``; cached, it never changes."""
    key = (size, h, w, device, dtype)
    base = _BASE_GRIDS.get(key)
    if base is None:
        offs = torch.arange(size, device=device, dtype=dtype) - size // 2
        base_x = (2.0 * offs + 1.0) / w - 1.0
        base_y = (2.0 * offs + 1.0) / h - 1.0
        base = torch.stack(torch.broadcast_tensors(base_x[None, :], base_y[:, None]), dim=-1)
        if len(_BASE_GRIDS) > 64:  # a guard for callers cycling through many image sizes
            _BASE_GRIDS.clear()
        _BASE_GRIDS[key] = base
    return base


def _window_grid(centers: Tensor, size: int, h: int, w: int, dtype: torch.dtype) -> Tensor:
    """``grid_sample`` grid ``(B, size, size, 2)`` hitting the pixel centres of each window."""
    base = _base_grid(size, h, w, centers.device, dtype)
    # grid_sample's last axis is (x, y) = (col, row), normalised to [-1, 1].
    ctr = centers.round().to(dtype)
    shift = torch.stack((ctr[:, 1] * (2.0 / w), ctr[:, 0] * (2.0 / h)), dim=-1)
    return base + shift[:, None, None, :]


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
    grid = _window_grid(position, size, *canvas.shape[-2:], canvas.dtype)
    views = (
        _sample(canvas, grid),
        _sample(target, grid),
        global_view(canvas, size),
        global_view(target, size),
    )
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
