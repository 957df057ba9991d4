"""Image quality metrics of a painting against its reference.

Images are ``(3, H, W)`` tensors (or ``(H, W, 3)`` arrays) in [0, 1]. The L2 is the paper's Eq. 3
(:func:`paint_rl.envs.sim.l2_loss`: the mean over pixels and channels of the squared difference),
reported on [0, 1] and on the 0-255 scale; PSNR and SSIM come from the same pair of images.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from paint_rl.envs.sim import l2_loss

__all__ = ["cumulative_reward", "image_metrics", "psnr", "ssim"]


def _as_chw(image: Tensor | np.ndarray) -> Tensor:
    t = torch.as_tensor(np.asarray(image) if not isinstance(image, Tensor) else image)
    if t.ndim != 3:
        raise ValueError(f"expected a 3-D image, got shape {tuple(t.shape)}")
    if t.shape[0] != 3 and t.shape[-1] == 3:
        t = t.permute(2, 0, 1)
    if t.dtype == torch.uint8:
        return t.float().div_(255.0)
    return t.float()


def psnr(mse: float) -> float:
    """Peak signal-to-noise ratio in dB of an MSE on [0, 1] (infinite for identical images)."""
    return math.inf if mse <= 0 else 10.0 * math.log10(1.0 / mse)


def ssim(image: Tensor | np.ndarray, target: Tensor | np.ndarray) -> float:
    """Structural similarity (scikit-image, colour, data range 1) of two images in [0, 1]."""
    from skimage.metrics import structural_similarity

    a = _as_chw(image).permute(1, 2, 0).cpu().numpy()
    b = _as_chw(target).permute(1, 2, 0).cpu().numpy()
    win = min(7, *a.shape[:2])
    win -= 1 - win % 2  # SSIM needs an odd window no larger than the image
    return float(structural_similarity(a, b, channel_axis=2, data_range=1.0, win_size=win))


def cumulative_reward(initial_loss: float, final_loss: float) -> float:
    """The paper's cumulative reward in percent: ``100 * (L_0 - L_T) / L_0``."""
    if initial_loss <= 0:
        return 0.0
    return 100.0 * (initial_loss - final_loss) / initial_loss


def image_metrics(
    image: Tensor | np.ndarray, target: Tensor | np.ndarray, *, initial_loss: float | None = None
) -> dict[str, float]:
    """``l2`` (on [0, 1]), ``l2_255`` (on 0-255), ``psnr`` (dB), ``ssim`` and, when ``initial_loss``
    (L2 on [0, 1] of the start canvas) is given, ``cumulative_reward`` in percent."""
    a, b = _as_chw(image), _as_chw(target)
    if a.shape != b.shape:
        raise ValueError(f"image {tuple(a.shape)} and target {tuple(b.shape)} differ in shape")
    mse = float(l2_loss(a[None], b[None].to(a.device)))
    out = {"l2": mse, "l2_255": mse * 255.0**2, "psnr": psnr(mse), "ssim": ssim(a, b)}
    if initial_loss is not None:
        out["cumulative_reward"] = cumulative_reward(initial_loss, mse)
    return out
