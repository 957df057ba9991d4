"""The whole-image greedy painter of issue 13: a reference to measure the runtime painter against.

One stroke at a time, over the whole image (no windows, no batches):

1. a position is drawn with probability proportional to the squared error of its pixel (a cell
   of 8 x 8 pixels in proportion to its error sum, then a pixel of the cell in proportion to its);
2. ``k`` (64) random capsules around it: centre within half a size of the position, width
   ``size * U(0.5, 1.5)``, length ``size * U(0, 2)``, uniform direction, where the size shrinks
   geometrically from ``short side / 8`` to ``short side / 80`` over the run (the budget);
3. every candidate in its least-squares colour (clamped to [0, 1]), its loss change in closed
   form; the best is painted if it lowers the loss.

Candidates are scored on the image average-pooled by ``q = max(1, floor(size / 8))`` (so that the
narrowest candidate is at least 4 pooled pixels wide) and painted at full resolution with
``paint_rl.render.raster``; ``exact=True`` scores at full resolution (slow for large sizes).

    PYTHONPATH=. python bench/whole_image_greedy.py IMAGE --strokes 1000 [--size 400]
"""

from __future__ import annotations

import argparse
import math
import time

import torch
import torch.nn.functional as F
from torch import Tensor

from paint_rl.render.geometry import capsule_distance
from paint_rl.render.raster import render_strokes


def _deltas(canvas: Tensor, target: Tensor, cover: Tensor) -> tuple[Tensor, Tensor]:
    """Loss change (sum of squares) and least-squares colour of each candidate.

    ``canvas``, ``target``: ``(3, h, w)``; ``cover``: ``(k, h, w)``.
    """
    x = canvas.flatten(1).T  # (P, 3)
    d = x - target.flatten(1).T
    a = cover.flatten(1)  # (k, P)
    a2 = a * a
    s_ad, s_adx = a @ d, a @ (d * x)
    s_a2 = a2.sum(1, keepdim=True)
    s_a2x, s_a2x2 = a2 @ x, a2 @ (x * x)
    c = ((s_a2x - s_ad) / s_a2.clamp_min(1e-12)).clamp(0.0, 1.0)
    delta = 2 * c * s_ad - 2 * s_adx + c * c * s_a2 - 2 * c * s_a2x + s_a2x2
    return delta.sum(1), c


@torch.no_grad()
def whole_image_greedy(
    target: Tensor,
    strokes: int,
    *,
    k: int = 64,
    seed: int = 0,
    exact: bool = False,
    first: float = 1 / 8,
    last: float = 1 / 80,
    cell: int = 8,
) -> tuple[Tensor, int]:
    """Paint ``target`` (``(3, H, W)`` in [0, 1]) on a white canvas; returns ``(canvas, painted)``."""
    g = torch.Generator().manual_seed(seed)
    _, h, w = target.shape
    canvas = torch.ones_like(target)
    sq = (canvas - target).square().sum(0)
    hc, wc = -(-h // cell), -(-w // cell)
    pad = (0, wc * cell - w, 0, hc * cell - h)
    cells = F.avg_pool2d(F.pad(sq, pad)[None, None], cell, divisor_override=1)[0, 0]
    short = min(h, w)
    painted = 0
    for t in range(strokes):
        size = short * first * (last / first) ** (t / max(1, strokes - 1))
        # position: a cell by its error, then a pixel of it by its error
        ci = int(torch.multinomial(cells.flatten().clamp_min(0) + 1e-20, 1, generator=g))
        r0, c0 = (ci // wc) * cell, (ci % wc) * cell
        block = sq[r0 : r0 + cell, c0 : c0 + cell]
        pi = int(torch.multinomial(block.flatten() + 1e-20, 1, generator=g))
        pos = torch.tensor([r0 + pi // block.shape[1], c0 + pi % block.shape[1]], dtype=torch.float32)
        # candidates (full-resolution pixels)
        u = torch.rand((k, 5), generator=g)
        centre = pos + (u[:, :2] - 0.5) * size
        width = size * (0.5 + u[:, 2])
        length = size * 2 * u[:, 3]
        angle = math.pi * u[:, 4]
        half = torch.stack([angle.sin(), angle.cos()], 1) * (length / 2)[:, None]
        p0, p1 = centre - half, centre + half
        # crop around the position, pooled by q
        q = 1 if exact else max(1, int(size // 8))
        reach = 0.5 * size + size + 0.75 * size + 2
        rr0 = max(0, int(pos[0] - reach) // q * q)
        cc0 = max(0, int(pos[1] - reach) // q * q)
        rr1 = min(h, int(math.ceil(pos[0] + reach)))
        cc1 = min(w, int(math.ceil(pos[1] + reach)))
        rr1 = rr0 + max(q, (rr1 - rr0) // q * q)
        cc1 = cc0 + max(q, (cc1 - cc0) // q * q)
        if rr1 > h or cc1 > w:  # the last pooled row/column would reach past the image
            rr1, cc1 = min(rr1, rr0 + (h - rr0) // q * q), min(cc1, cc0 + (w - cc0) // q * q)
        if rr1 <= rr0 or cc1 <= cc0:
            continue
        x = canvas[:, rr0:rr1, cc0:cc1]
        y = target[:, rr0:rr1, cc0:cc1]
        if q > 1:
            x, y = F.avg_pool2d(x[None], q)[0], F.avg_pool2d(y[None], q)[0]
        ph, pw = x.shape[1:]
        rows = torch.arange(ph, dtype=torch.float32).view(1, ph, 1)
        cols = torch.arange(pw, dtype=torch.float32).view(1, 1, pw)
        origin = torch.tensor([rr0, cc0], dtype=torch.float32)
        # full-res coordinate f maps to pooled (f - origin + 0.5) / q - 0.5
        pp0, pp1 = (p0 - origin + 0.5) / q - 0.5, (p1 - origin + 0.5) / q - 0.5
        dist = capsule_distance(pp0, pp1, rows, cols)
        cover = ((width / q / 2)[:, None, None] + 0.5 - dist).clamp(0.0, 1.0)
        delta, colour = _deltas(x, y, cover)
        best = int(delta.argmin())
        if not float(delta[best]) < 0:
            continue
        # paint the best at full resolution and update the error map
        b0, b1, bw = p0[best : best + 1], p1[best : best + 1], width[best : best + 1]
        pad_ = float(bw) / 2 + 2.5
        lo_r = max(0, int(math.floor(min(b0[0, 0], b1[0, 0]) - pad_)))
        hi_r = min(h, int(math.ceil(max(b0[0, 0], b1[0, 0]) + pad_)))
        lo_c = max(0, int(math.floor(min(b0[0, 1], b1[0, 1]) - pad_)))
        hi_c = min(w, int(math.ceil(max(b0[0, 1], b1[0, 1]) + pad_)))
        # cell-aligned so the cell sums can be recomputed
        lo_r, lo_c = lo_r // cell * cell, lo_c // cell * cell
        hi_r, hi_c = min(h, -(-hi_r // cell) * cell), min(w, -(-hi_c // cell) * cell)
        if hi_r <= lo_r or hi_c <= lo_c:
            continue
        region = canvas[None, :, lo_r:hi_r, lo_c:hi_c]
        org = torch.tensor([[lo_r, lo_c]], dtype=torch.float32)
        canvas[:, lo_r:hi_r, lo_c:hi_c] = render_strokes(
            region, b0, b1, bw, colour[best : best + 1], origin=org
        )[0]
        sq[lo_r:hi_r, lo_c:hi_c] = (
            (canvas[:, lo_r:hi_r, lo_c:hi_c] - target[:, lo_r:hi_r, lo_c:hi_c]).square().sum(0)
        )
        part = sq[lo_r:hi_r, lo_c:hi_c]
        ph2, pw2 = -(-part.shape[0] // cell) * cell, -(-part.shape[1] // cell) * cell
        part = F.pad(part, (0, pw2 - part.shape[1], 0, ph2 - part.shape[0]))
        cells[lo_r // cell : lo_r // cell + ph2 // cell, lo_c // cell : lo_c // cell + pw2 // cell] = (
            F.avg_pool2d(part[None, None], cell, divisor_override=1)[0, 0]
        )
        painted += 1
    return canvas, painted


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("image")
    parser.add_argument("--strokes", type=int, default=1000)
    parser.add_argument("--size", type=int, default=400, help="centre crop side (0: whole image)")
    parser.add_argument("--k", type=int, default=64)
    parser.add_argument("--exact", action="store_true", help="score candidates at full resolution")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    target = load_crop(args.image, args.size)
    start = time.perf_counter()
    canvas, painted = whole_image_greedy(target, args.strokes, k=args.k, seed=args.seed, exact=args.exact)
    seconds = time.perf_counter() - start
    m = png_metrics(canvas, target)
    print(f"{painted} strokes in {seconds:.1f} s: {m}")


def load_crop(path, size: int) -> Tensor:
    """The centre ``size`` x ``size`` crop of an image file, upscaled first (bicubic, aspect kept)
    when its short side is under ``size``, as ``paint-rl table3`` does; the whole image when
    ``size`` is 0."""
    import numpy as np
    from PIL import Image

    image = Image.open(path).convert("RGB")
    if size and min(image.size) < size:
        scale = size / min(image.size)
        image = image.resize(
            (max(size, math.ceil(image.size[0] * scale)), max(size, math.ceil(image.size[1] * scale))),
            Image.Resampling.BICUBIC,
        )
    array = np.asarray(image)
    if size:
        h, w = array.shape[:2]
        r, c = (h - size) // 2, (w - size) // 2
        array = array[r : r + size, c : c + size]
    return torch.from_numpy(array.copy()).permute(2, 0, 1).float() / 255.0


def png_metrics(image: Tensor, target: Tensor) -> dict:
    """Metrics of the painting as an 8-bit PNG would store it, against the 8-bit target; the
    cumulative reward is from the white canvas."""
    from paint_rl.painter.metrics import image_metrics

    quantised = image.clamp(0, 1).mul(255).round().div(255)
    initial = float((1.0 - target).square().mean())
    m = image_metrics(quantised, target, initial_loss=initial)
    return {key: m[key] for key in ("cumulative_reward", "l2_255", "psnr", "ssim")}


if __name__ == "__main__":
    main()
