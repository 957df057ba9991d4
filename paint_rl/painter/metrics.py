"""Image quality metrics of a painting against its reference.

Images are ``(3, H, W)`` tensors (or ``(H, W, 3)`` arrays) in [0, 1]. The L2 is the paper's Eq. 3
(:func:`paint_rl.envs.sim.l2_loss`: the mean over pixels and channels of the squared difference),
reported on [0, 1] and on the 0-255 scale; PSNR and SSIM come from the same pair of images. SSIM is
scikit-image's definition computed in torch (importing scikit-image costs more than the metric).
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
    """Structural similarity of two colour images in [0, 1]: scikit-image's
    ``structural_similarity(a, b, channel_axis=-1, data_range=1.0)`` computed in torch.

    The same definition (Wang et al. 2004, as scikit-image implements it by default): means,
    sample variances and covariance (``N / (N - 1)``) over a uniform ``7 x 7`` window (the largest
    odd window up to 7 that fits a smaller image), ``K1 = 0.01``, ``K2 = 0.03``, the SSIM map
    averaged over the windows that lie inside the image (scikit-image's crop of the border) and
    over the channels. Computed in float32 on values shifted by -0.5 (which leaves variances and
    covariances as they are and halves the cancellation in them), in bands of 16 rows so that the
    temporaries stay small (in cache); it agrees with scikit-image to about 1e-6.
    """
    a, b = _as_chw(image), _as_chw(target)
    if a.shape != b.shape:
        raise ValueError(f"image {tuple(a.shape)} and target {tuple(b.shape)} differ in shape")
    b = b.to(a.device)
    c, h, w = a.shape
    k = min(_SSIM_WINDOW, h, w)
    k -= 1 - k % 2  # an odd window no larger than the image
    if k < 3:
        raise ValueError(f"SSIM needs an image of at least 3 x 3 pixels, got {w} x {h}")
    oh, ow = h - k + 1, w - k + 1
    cn = k * k / (k * k - 1)  # sample (co)variances
    c1, c2 = _SSIM_K1**2, _SSIM_K2**2
    total = torch.zeros((), dtype=torch.float64, device=a.device)
    with torch.no_grad():
        for r in range(0, oh, _SSIM_BAND):
            rows = slice(r, min(oh, r + _SSIM_BAND) + k - 1)
            x, y = a[:, rows] - 0.5, b[:, rows] - 0.5
            # window means of x, y, x^2 + y^2 (only the sum of the variances is needed) and xy
            stack = torch.cat([x, y, torch.addcmul(x * x, y, y), x * y])
            mx, my, ms, mxy = _window_sum(_window_sum(stack, 1, k), 2, k).mul_(1.0 / (k * k)).split(c)
            mxmy = mx * my
            mm = torch.addcmul(mx * mx, my, my)
            den = ms.sub_(mm).mul_(cn).add_(c2)  # vx + vy + C2
            num = mxy.sub_(mxmy).mul_(2 * cn).add_(c2)  # 2 vxy + C2
            ux, uy = mx.add_(0.5), my.add_(0.5)
            num.mul_((ux * uy).mul_(2).add_(c1))
            den.mul_(torch.addcmul(ux * ux, uy, uy).add_(c1))
            total += num.div_(den).sum(dtype=torch.float64)
    return float(total) / (c * oh * ow)


_SSIM_WINDOW, _SSIM_K1, _SSIM_K2 = 7, 0.01, 0.03
_SSIM_BAND = 16  # output rows per band: the band's temporaries stay in cache


def _window_sum(x: Tensor, dim: int, k: int) -> Tensor:
    """Sums of ``k`` consecutive entries of ``x`` along ``dim`` (stride 1, windows inside ``x``),
    from partial sums of 1, 2, 4, ... entries (``k = 7``: 4 additions a value instead of 6)."""
    n = x.shape[dim] - k + 1
    terms, part, width, offset = [], x, 1, 0
    while True:
        if k & width:
            terms.append(part.narrow(dim, offset, n))
            offset += width
        if 2 * width > k:
            break
        m = part.shape[dim] - width
        part = part.narrow(dim, 0, m) + part.narrow(dim, width, m)
        width *= 2
    out = terms[0] + terms[1] if len(terms) > 1 else terms[0].clone()
    for t in terms[2:]:
        out += t
    return out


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
