"""Image tensors as 8-bit pixels: the one conversion every writer and viewer uses."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["to_hwc8", "to_uint8"]


def to_uint8(image: Tensor) -> Tensor:
    """``(..., 3, H, W)`` floats in [0, 1] as uint8 of the same shape (clamped, rounded to nearest)."""
    return image.clamp(0, 1).mul(255).round().to(torch.uint8)


def to_hwc8(image: Tensor) -> np.ndarray:
    """A ``(3, H, W)`` float image as an ``(H, W, 3)`` uint8 NumPy array (for PIL and viewers)."""
    return to_uint8(image.detach()).permute(1, 2, 0).cpu().numpy()
