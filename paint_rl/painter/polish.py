"""Joint refinement of a painted stroke list ("polish"): every stroke's end points, width and
colour moved together by gradient descent on the L2 loss of the whole painting.

The greedy search (:mod:`paint_rl.painter.stroke_search`) chooses each stroke once, for the canvas
of its moment; later strokes change what an earlier one should have been. :func:`polish` takes the
finished list and improves all strokes at once, keeping their number and order:

1. **Layers.** Each stroke gets a fixed region: its bounding box grown by ``pad`` pixels. Strokes
   are put in layers so that regions in one layer are disjoint and a stroke lies in a later layer
   than every earlier stroke whose region meets its own (a per-pixel record of the last layer,
   :func:`layers`). Painting layer by layer is then painting in list order.
2. **Forward.** At each step the pixels each stroke may cover now are listed, row by row (the
   chord of its capsule of radius ``w / 2 + 0.5`` on each pixel row, :func:`row_spans`, clipped
   to its region): a fifth to a third of its region's pixels, the rest of a region being room for
   the stroke to move into. At those samples the round brush's coverage
   ``clamp(w / 2 + 0.5 - d, 0, 1)`` is computed for all strokes at once (``d`` the distance to the
   stroke's segment, with a small epsilon so that it has a gradient everywhere), then the canvas
   is painted layer by layer: a layer's samples are distinct pixels, so one ``gather`` and one
   ``scatter_`` each. The canvas under each sample is kept.
3. **Backward, by hand.** From ``dL/dx = 2 (x - t) / (3 H W)`` layer by layer in reverse order:
   compositing ``x' = x + a (c - x)`` gives ``dL/dc = sum a g``, ``dL/da = sum_rgb (c - x) g`` and
   ``dL/dx = (1 - a) g``. The coverage changes only in its anti-aliased band, where
   ``da/dw = 1/2`` and the distance moves with the segment's closest point ``p0 + t (p1 - p0)``
   (``t`` is optimal or clamped, so its own change does not count): ``dd/dp0 = -(1 - t) e / d``,
   ``dd/dp1 = -t e / d`` with ``e`` the pixel's offset from it (tested against autograd). The
   samples come stroke by stroke, so each stroke's gradient is a segment sum. No full-canvas
   copies: a step costs about two paintings of the list.
4. **Adam** (:class:`Adam`) on end points, widths and colours (colours clamped to [0, 1], widths
   to at least ``min_width`` and at most ``pad`` more than they were; a stroke never leaves its
   region: its end points are clamped so that its reach stays inside, except across the image's
   edges). The first ``fixed`` strokes are not moved (by default the large first strokes whose
   regions hold half of all the regions' pixels).
5. **Exact result.** The refined list is re-rendered exactly (:meth:`StrokeList.render`, the
   painter's own renderer): the returned image is what the stroke list replays. If the refined list
   is not better than the input it is not used.

Only the default round brush with opacity 1 is polished (other brushes' coverage is not this
closed form); :func:`polish` refuses others.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import Tensor

from paint_rl.render.geometry import stroke_box
from paint_rl.render.strokes import StrokeList, row_spans

log = logging.getLogger(__name__)

__all__ = ["Adam", "PolishResult", "layers", "loss_and_grads", "polish"]


@dataclass
class PolishResult:
    """What :func:`polish` returns: the strokes (refined, or the input if refining did not help),
    their exact rendering, the loss before and after, and the loss of each iteration."""

    strokes: StrokeList
    image: Tensor
    loss_before: float
    loss_after: float
    history: list[float]
    seconds: float
    used: bool

    @property
    def steps(self) -> int:
        """The gradient steps taken."""
        return len(self.history)


def layers(boxes: Tensor, height: int, width: int) -> Tensor:
    """Layer of each box ``(r0, c0, r1, c1)`` (end exclusive, in list order): one more than the
    highest layer among earlier boxes that share a pixel with it, so boxes of one layer are
    disjoint and list order is kept wherever boxes meet."""
    last = np.full((height, width), -1, dtype=np.int64)
    out = np.empty(boxes.shape[0], dtype=np.int64)
    for i, (r0, c0, r1, c1) in enumerate(boxes.tolist()):
        region = last[r0:r1, c0:c1]
        layer = int(region.max()) + 1 if region.size else 0
        region[...] = layer
        out[i] = layer
    return torch.from_numpy(out)


def _regions(p0: Tensor, p1: Tensor, wd: Tensor, h: int, w: int, pad: int) -> Tensor:
    """Each stroke's region: its bounding box grown by ``pad`` pixels, clipped to the image."""
    boxes = stroke_box(p0, p1, wd, h, w)
    boxes[:, :2] = (boxes[:, :2] - pad).clamp_min(0)
    boxes[:, 2] = (boxes[:, 2] + pad).clamp(max=h)
    boxes[:, 3] = (boxes[:, 3] + pad).clamp(max=w)
    return boxes


def _part(strokes: StrokeList, a: int, b: int) -> StrokeList:
    """Strokes ``a:b`` of a list."""
    return replace(strokes, **{k: getattr(strokes, k)[a:b] for k in StrokeList._tensor_fields()})


class _Plan:
    """The strokes in layer order (:func:`layers`), their regions, and where each layer begins."""

    def __init__(self, boxes: Tensor, h: int, w: int):
        layer = layers(boxes, h, w)
        self.order = torch.argsort(layer, stable=True)  # by layer, list order within one
        self.boxes = boxes[self.order]
        count = torch.bincount(layer, minlength=int(layer.max()) + 1 if layer.numel() else 0)
        self.starts = torch.cat([torch.zeros(1, dtype=torch.long), count.cumsum(0)])  # strokes
        self.size = (h, w)


def _samples(plan: _Plan, p0: Tensor, p1: Tensor, wd: Tensor):
    """The pixels each stroke (``p0``, ``p1``, ``wd`` in ``plan``'s order) may cover now, inside its
    region, as samples grouped by stroke: their ``stroke``, ``row``, ``col`` (floats) and flat
    ``pixel`` index; the samples of each stroke (``counts``) and the sample offsets of the layers
    (a list, one more than the layers)."""
    h, w = plan.size
    sid, row, col0, count = row_spans(p0, p1, wd / 2 + 0.5, h, w)
    box = plan.boxes.index_select(0, sid).to(row.dtype)
    lo = torch.maximum(col0, box[:, 1])
    count = (torch.minimum(col0 + count.to(col0.dtype), box[:, 3]) - lo).clamp_min(0).long()
    count = torch.where((row >= box[:, 0]) & (row < box[:, 2]), count, 0)  # rows of the region only
    span = torch.repeat_interleave(torch.arange(count.numel()), count)
    within = torch.arange(span.numel()) - (count.cumsum(0) - count).index_select(0, span)
    stroke = sid.index_select(0, span)
    rows = row.index_select(0, span)
    cols = lo.index_select(0, span) + within.to(lo.dtype)
    pixel = rows.long() * w + cols.long()
    counts = torch.bincount(stroke, minlength=p0.shape[0])
    first = torch.cat([torch.zeros(1, dtype=torch.long), counts.cumsum(0)])
    return stroke, rows, cols, pixel, counts, first.index_select(0, plan.starts).tolist()


def _coverage(p0, p1, wd, stroke, rows, cols):
    """The round brush's coverage at the samples, and what its gradient needs (the module
    docstring, step 3): ``t``, where each sample's closest point lies on the segment; ``e / d`` as
    its two components, zero outside the anti-aliased band (where the coverage is strictly between
    0 and 1); and that band."""
    a, b = p0.index_select(0, stroke), p1.index_select(0, stroke)
    dr, dc = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    pr, pc = rows - a[:, 0], cols - a[:, 1]
    t = ((pr * dr + pc * dc) / (dr * dr + dc * dc + 1e-6)).clamp_(0.0, 1.0)
    er, ec = pr - t * dr, pc - t * dc
    d = (er * er + ec * ec + 1e-6).sqrt_()
    raw = (wd.index_select(0, stroke) / 2 + 0.5) - d
    cov = raw.clamp(0.0, 1.0)
    band = (raw > 0) & (raw < 1)
    scale = band / d
    return cov, t, er.mul_(scale), ec.mul_(scale), band


@torch.no_grad()
def loss_and_grads(
    p0: Tensor, p1: Tensor, wd: Tensor, col: Tensor, plan: _Plan, canvas: Tensor, target: Tensor
) -> tuple[float, list[Tensor]]:
    """The mean squared error of the strokes painted over ``canvas`` (``(3, H, W)``) layer by
    layer (``plan``), and its gradients with respect to ``p0``, ``p1``, ``wd`` and ``col``
    (the module docstring, steps 2 and 3)."""
    _, h, w = canvas.shape
    order = plan.order
    a, b, width = p0.index_select(0, order), p1.index_select(0, order), wd.index_select(0, order)
    stroke, rows, cols, pixel, counts, bounds = _samples(plan, a, b, width)
    cov, t, fr, fc, band = _coverage(a, b, width, stroke, rows, cols)
    colour = col.index_select(0, order).index_select(0, stroke).t()  # (3, S)
    runs = [(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True) if hi > lo]
    flat = canvas.reshape(3, -1).clone()
    under = torch.empty_like(colour)  # the canvas each sample's stroke is painted over
    for lo, hi in runs:  # a layer's pixels are distinct: one gather, one scatter
        at = pixel[lo:hi][None].expand(3, -1)
        x = flat.gather(1, at)
        under[:, lo:hi] = x
        flat.scatter_(1, at, x + cov[lo:hi] * (colour[:, lo:hi] - x))
    diff = flat.sub_(target.reshape(3, -1))
    loss = float(diff.square().mean())
    g = diff.mul_(2.0 / (3 * h * w))
    g_at = torch.empty_like(colour)  # dL/dx' at each sample: after its stroke is painted
    for lo, hi in reversed(runs):
        at = pixel[lo:hi][None].expand(3, -1)
        x = g.gather(1, at)
        g_at[:, lo:hi] = x
        g.scatter_(1, at, x * (1 - cov[lo:hi]))
    d_cov = ((colour - under) * g_at).sum(0)
    ar, ac = d_cov * fr, d_cov * fc
    art, act = ar * t, ac * t
    d_col = cov * g_at
    terms = [ar - art, ac - act, art, act, 0.5 * d_cov * band, *d_col]
    # the samples come stroke by stroke: a segment sum each (no (S, 8) copy, no scattered adds)
    per_stroke = torch.stack([torch.segment_reduce(v, "sum", lengths=counts) for v in terms], 1)
    out = torch.empty_like(per_stroke).index_copy_(0, order, per_stroke)  # back to list order
    return loss, [out[:, 0:2], out[:, 2:4], out[:, 4], out[:, 5:8]]


class Adam:
    """Adam (Kingma and Ba, 2015) with ``torch.optim.Adam``'s defaults and arithmetic, on tensors
    whose gradients are handed to :meth:`step`. Written out because ``torch.optim`` imports
    ``torch._dynamo`` when its first optimiser is made: one to two seconds of every polished
    painting in a fresh process, more than the polish itself takes on a small one."""

    def __init__(self, params: list[tuple[Tensor, float]], betas=(0.9, 0.999), eps: float = 1e-8):
        self.params = params
        self.betas, self.eps, self.steps = betas, eps, 0
        self.moments = [(torch.zeros_like(p), torch.zeros_like(p)) for p, _ in params]

    @torch.no_grad()
    def step(self, grads: list[Tensor]) -> None:
        """One update of each tensor by its gradient (in the order the tensors were given)."""
        self.steps += 1
        b1, b2 = self.betas
        c1, c2 = 1 - b1**self.steps, 1 - b2**self.steps
        for (p, lr), (m, v), g in zip(self.params, self.moments, grads, strict=True):
            m.lerp_(g, 1 - b1)
            v.mul_(b2).addcmul_(g, g, value=1 - b2)
            p.addcdiv_(m, (v.sqrt() / math.sqrt(c2)).add_(self.eps), value=-lr / c1)


def polish(
    strokes: StrokeList,
    target: Tensor,
    *,
    steps: int = 60,
    lr_position: float = 0.3,
    lr_width: float = 0.1,
    lr_color: float = 0.01,
    pad: int = 6,
    min_width: float = 1.0,
    background: float | Tensor = 1.0,
    fixed: int | None = None,
    work: float | None = None,
    min_steps: int = 10,
    on_step=None,
) -> PolishResult:
    """Refine all ``strokes`` (painted on a ``background`` canvas: a grey level, or the starting
    ``(3, H, W)`` canvas) jointly toward ``target`` (``(3, H, W)`` in [0, 1]) with ``steps`` Adam
    iterations; see the module docstring.

    ``fixed``: the first ``fixed`` strokes are kept as they are (painted once into the starting
    canvas); ``None``: the shortest prefix whose regions hold half of all the strokes' region
    pixels (the large first strokes of a coarse-to-fine painting hold most of them, so that is
    where the time would go, for little gain).

    ``work``: at most this many region pixels times steps (a step costs about the pixels of the
    regions of the strokes it moves): ``steps`` is lowered to fit, and if fewer than ``min_steps``
    fit, nothing is done. ``on_step(i, loss, steps)`` is called after each iteration. Raises
    ``ValueError`` for a brush other than ``"round"``, opacities other than 1, or a target whose
    size is not the list's.
    """
    h, w = strokes.height, strokes.width_px
    if tuple(target.shape) != (3, h, w):
        raise ValueError(f"target is {tuple(target.shape)}, the stroke list's image (3, {h}, {w})")
    if strokes.brush != "round":
        raise ValueError(f"polish: only the round brush can be polished, not {strokes.brush!r}")
    if len(strokes) and not bool((strokes.alpha == 1).all()):
        raise ValueError("polish: only opaque strokes (alpha 1) can be polished")
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    start = time.perf_counter()
    target = target.detach().float().cpu()
    n = len(strokes)
    if isinstance(background, Tensor):
        if tuple(background.shape) != (3, h, w):
            raise ValueError(f"background is {tuple(background.shape)}, the image (3, {h}, {w})")
        start_canvas = background.detach().float().cpu()
    else:
        start_canvas = torch.full((3, h, w), float(background))
    if fixed is None and n:
        area = _regions(strokes.p0, strokes.p1, strokes.width, h, w, pad)
        area = (area[:, 2:] - area[:, :2]).prod(1).double().cumsum(0)
        fixed = int(torch.searchsorted(area, area[-1] / 2))
    fixed = min(max(0, int(fixed or 0)), n)
    # the kept strokes once, then the others over them: the input's painting, stroke by stroke in order
    base = strokes.render(start_canvas.clone(), stop=fixed)
    before_image = strokes.render(base.clone(), start=fixed)
    before = float((before_image - target).square().mean())
    if n == 0 or steps == 0:
        return PolishResult(strokes, before_image, before, before, [], time.perf_counter() - start, False)
    whole = strokes
    strokes = _part(strokes, fixed, n)
    n = len(strokes)
    p0 = strokes.p0.detach().float().clone()
    p1 = strokes.p1.detach().float().clone()
    wd = strokes.width.detach().float().clone()
    col = strokes.color.detach().float().clone()
    boxes = _regions(p0, p1, wd, h, w, pad)
    if work is not None:  # a step costs about the pixels of the regions of the strokes it moves
        pixels = float((boxes[:, 2:] - boxes[:, :2]).prod(1).double().sum())
        steps = min(steps, int(work // max(pixels, 1.0)))
        if steps < min_steps:
            log.info(
                "polish: skipped, %d steps would fit the work budget (%.0f region pixels)", steps, pixels
            )
            return PolishResult(whole, before_image, before, before, [], time.perf_counter() - start, False)
    plan = _Plan(boxes, h, w)
    # a stroke's segment keeps its reach (w / 2 + 1.5) inside its region, except across the
    # image's own edges (what it paints past them does not count)
    inf = torch.tensor(float("inf"))
    lo = torch.where(boxes[:, :2] > 0, boxes[:, :2].float(), -inf)
    hi = torch.where(boxes[:, 2:] < torch.tensor([h, w]), boxes[:, 2:].float() - 1, inf)
    max_width = wd + pad
    opt = Adam([(p0, lr_position), (p1, lr_position), (wd, lr_width), (col, lr_color)])
    history = []
    for step in range(steps):
        loss, grads = loss_and_grads(p0, p1, wd, col, plan, base, target)
        history.append(loss)
        opt.step(grads)
        col.clamp_(0.0, 1.0)
        wd.copy_(torch.minimum(wd.clamp(min=min_width), max_width))
        reach = wd[:, None] / 2 + 1.5
        for p in (p0, p1):
            p.copy_(torch.minimum(torch.maximum(p, lo + reach), hi - reach))
        if on_step is not None:
            on_step(step, loss, steps)
    refined = replace(strokes, p0=p0, p1=p1, width=wd, color=col)
    if fixed:
        refined = StrokeList.concat([_part(whole, 0, fixed), refined], h, w, whole.brush)
    strokes = whole
    # the kept strokes are painted in base already: the rest over them is the whole list's replay
    image = refined.render(base.clone(), start=fixed)
    after = float((image - target).square().mean())
    seconds = time.perf_counter() - start
    log.info(
        "polish: %d strokes (the first %d kept as they were), %d steps in %.1f s, L2 %.6f -> %.6f",
        len(whole),
        fixed,
        steps,
        seconds,
        before,
        after,
    )
    if after >= before:
        return PolishResult(strokes, before_image, before, before, history, seconds, False)
    return PolishResult(refined, image, before, after, history, seconds, True)
