"""Image tensors as 8-bit pixels: the one conversion every writer and viewer uses."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["grid_sheet", "to_hwc8", "to_uint8"]


def to_uint8(image: Tensor) -> Tensor:
    """``(..., 3, H, W)`` floats in [0, 1] as uint8 of the same shape (clamped, rounded to nearest)."""
    return image.clamp(0, 1).mul(255).round().to(torch.uint8)


def to_hwc8(image: Tensor) -> np.ndarray:
    """A ``(3, H, W)`` float image as an ``(H, W, 3)`` uint8 NumPy array (for PIL and viewers)."""
    return to_uint8(image.detach()).permute(1, 2, 0).cpu().numpy()


def grid_sheet(rows: list[list[Tensor]], labels: list[str], tile: int, *, head: int = 18, pad: int = 4):
    """A PIL image of ``rows`` of ``(3, H, W)`` float images, ``tile`` pixels wide each, under one
    label per column; each row keeps the aspect ratio of its first image."""
    from PIL import Image, ImageDraw

    heights = [round(tile * row[0].shape[-2] / row[0].shape[-1]) for row in rows]
    width = len(labels) * (tile + pad) + pad
    sheet = Image.new("RGB", (width, head + sum(heights) + pad * (len(rows) + 1)), "white")
    draw = ImageDraw.Draw(sheet)
    for j, label in enumerate(labels):
        draw.text((pad + j * (tile + pad) + 2, 3), label, fill="black")
    top = head + pad
    for row, h in zip(rows, heights, strict=True):
        for j, image in enumerate(row):
            cell = Image.fromarray(to_hwc8(image), "RGB").resize((tile, h), Image.Resampling.LANCZOS)
            sheet.paste(cell, (pad + j * (tile + pad), top))
        top += h + pad
    return sheet
