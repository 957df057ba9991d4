"""Joint refinement of a painted stroke list ("polish"): every stroke's end points, width and
colour moved together by gradient descent on the L2 loss of the whole painting.

The greedy search (:mod:`paint_rl.painter.stroke_search`) chooses each stroke once, for the canvas
of its moment; later strokes change what an earlier one should have been. :func:`polish` takes the
finished list and improves all strokes at once, keeping their number and order:

1. **Layers.** Each stroke gets a fixed region: its bounding box grown by ``pad`` pixels. Strokes
   are put in layers so that regions in one layer are disjoint and a stroke lies in a later layer
   than every earlier stroke whose region meets its own (a per-pixel record of the last layer,
   :func:`layers`). Painting layer by layer is then painting in list order.
2. **Forward.** The canvas is painted layer by layer with the round brush's coverage
   ``clamp(w / 2 + 0.5 - d, 0, 1)`` (``d`` the distance to the stroke's segment, computed with a
   small epsilon so that it has a gradient everywhere) inside each stroke's region, in place; the
   pixels each layer covers are kept.
3. **Backward, by hand.** From ``dL/dx = 2 (x - t) / (3 H W)`` layer by layer in reverse order:
   compositing ``x' = x + a (c - x)`` gives ``dL/dc = sum a g``, ``dL/da = sum_rgb (c - x) g`` and
   ``dL/dx = (1 - a) g``. The coverage changes only in its anti-aliased band, where
   ``da/dw = 1/2`` and the distance moves with the segment's closest point (:func:`_geometry_grads`;
   tested against autograd). No full-canvas copies, so an iteration costs about two paintings of
   the list.
4. **Adam** on end points, widths and colours (colours clamped to [0, 1], widths to at least
   ``min_width`` and at most ``pad`` more than they were; a stroke never leaves its region: its
   end points are clamped so that its reach stays inside, except across the image's edges). The
   first ``fixed`` strokes are not moved (by default the large first strokes whose regions hold
   half of all the regions' pixels).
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
from paint_rl.render.strokes import StrokeList

log = logging.getLogger(__name__)

__all__ = ["PolishResult", "layers", "loss_and_grads", "polish"]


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


class _Chunk:
    """Strokes of one layer with regions of similar shape, padded to a common ``eh x ew``."""

    def __init__(self, idx: Tensor, boxes: Tensor, width: int, dummy: int):
        self.idx = idx
        b = boxes[idx]
        eh, ew = (int(v) for v in (b[:, 2:] - b[:, :2]).amax(0))
        rows = b[:, 0, None] + torch.arange(eh)[None]  # (n, eh)
        cols = b[:, 1, None] + torch.arange(ew)[None]  # (n, ew)
        inside = (rows < b[:, 2:3])[:, :, None] & (cols < b[:, 3:4])[:, None, :]
        flat = rows[:, :, None] * width + cols[:, None, :]
        # pixels outside a stroke's own region point at a dummy pixel past the image
        self.flat = torch.where(inside, flat, torch.full_like(flat, dummy)).reshape(-1)
        self.inside = inside
        self.rows = rows.float()[:, :, None]
        self.cols = cols.float()[:, None, :]
        self.shape = (idx.numel(), eh, ew)

    @property
    def pixels(self) -> int:
        """The chunk's padded pixels: what its tensors hold per stroke parameter pass."""
        n, eh, ew = self.shape
        return n * eh * ew


def _coverage(p0: Tensor, p1: Tensor, wd: Tensor, chunk: _Chunk, *, parts: bool = False):
    """``(n, eh, ew)`` round-brush coverage of the chunk's strokes in their regions. With
    ``parts``, also what its gradient needs (:func:`_geometry_grads`): the projection ``t`` of
    each pixel on the segment, its offset ``(er, ec)`` from its closest point there divided by
    the distance ``d`` (with a small epsilon), both zero outside the anti-aliased band where the
    coverage is strictly between 0 and 1, and that band."""
    r0, c0 = p0[:, 0, None, None], p0[:, 1, None, None]
    dr, dc = (p1[:, 0] - p0[:, 0])[:, None, None], (p1[:, 1] - p0[:, 1])[:, None, None]
    pr, pc = chunk.rows - r0, chunk.cols - c0
    t = ((pr * dr + pc * dc) / (dr * dr + dc * dc + 1e-6)).clamp_(0.0, 1.0)
    er, ec = pr - t * dr, pc - t * dc
    d = (er * er + ec * ec + 1e-6).sqrt_()
    raw = (wd[:, None, None] / 2 + 0.5) - d
    cov = raw.clamp(0.0, 1.0).mul_(chunk.inside)
    if not parts:
        return cov
    band = (raw > 0) & (raw < 1) & chunk.inside
    scale = band / d
    return cov, t, er.mul_(scale), ec.mul_(scale), band


def _geometry_grads(d_cov: Tensor, t: Tensor, fr: Tensor, fc: Tensor, band: Tensor):
    """Gradients of the loss with respect to ``p0``, ``p1`` (``(n, 2)``) and the width (``(n,)``)
    from its gradient ``d_cov`` with respect to the coverage: the coverage ``w / 2 + 0.5 - d``
    changes only in the band; the distance to a segment moves with its closest point
    ``p0 + t (p1 - p0)`` (``t`` is optimal or clamped, so its own change does not count):
    ``dd/dp0 = -(1 - t) e / d``, ``dd/dp1 = -t e / d`` with ``e`` the pixel's offset from it
    (``(fr, fc)`` is ``e / d`` in the band, 0 outside it)."""
    gw = 0.5 * (d_cov * band).sum((1, 2))
    ar, ac = d_cov * fr, d_cov * fc
    g1 = torch.stack([(ar * t).sum((1, 2)), (ac * t).sum((1, 2))], 1)
    g0 = torch.stack([ar.sum((1, 2)), ac.sum((1, 2))], 1) - g1
    return g0, g1, gw


# a chunk pads its regions to their largest height and width; it takes one more region while
# its padded pixels stay within SLACK times the regions' own, plus FLOOR (small regions share a
# chunk, each chunk's few calls costing more than a little padding)
SLACK, FLOOR = 1.25, 4096


def _groups(sizes: list[tuple[int, int]]) -> list[list[int]]:
    """Regions of ``(height, width)`` ``sizes`` in groups that pad little: ordered by height band
    (heights within a factor of 2^(1/4)) then width, and cut wherever the next one would take the
    group's padded pixels past ``SLACK`` times its own plus ``FLOOR``."""
    order = sorted(
        range(len(sizes)), key=lambda j: (math.floor(4 * math.log2(max(sizes[j][0], 1))), sizes[j][1])
    )
    groups: list[list[int]] = []
    group: list[int] = []
    top_h = top_w = area = 0
    for j in order:
        rh, rw = sizes[j]
        th, tw = max(top_h, rh), max(top_w, rw)
        if group and (len(group) + 1) * th * tw > SLACK * (area + rh * rw) + FLOOR:
            groups.append(group)
            group, th, tw, area = [], rh, rw, 0
        group.append(j)
        top_h, top_w, area = th, tw, area + rh * rw
    if group:
        groups.append(group)
    return groups


def _chunks(boxes: Tensor, h: int, w: int) -> list[_Chunk]:
    """The strokes of each layer (:func:`layers`) of ``boxes``, in chunks of regions of similar
    shape (:func:`_groups`), in painting order (a layer's regions are disjoint, so the order of
    its chunks does not matter)."""
    layer = layers(boxes, h, w)
    chunks = []
    for k in range(int(layer.max()) + 1 if layer.numel() else 0):
        members = torch.nonzero(layer == k)[:, 0]
        if members.numel() == 0:
            continue
        sizes = [tuple(v) for v in (boxes[members, 2:] - boxes[members, :2]).tolist()]
        for group in _groups(sizes):
            chunks.append(_Chunk(members[torch.tensor(group)], boxes, w, h * w))
    return chunks


@torch.no_grad()
def loss_and_grads(
    p0: Tensor, p1: Tensor, wd: Tensor, col: Tensor, chunks: list[_Chunk], canvas: Tensor, target: Tensor
) -> tuple[float, list[Tensor]]:
    """The mean squared error of the strokes painted over ``canvas`` (``(3, H, W)``) layer by
    layer (``chunks``), and its gradients with respect to ``p0``, ``p1``, ``wd`` and ``col``
    (the module docstring, steps 2 and 3)."""
    _, h, w = canvas.shape
    dummy = h * w
    flat = torch.zeros(3, dummy + 1)  # the dummy pixel stays finite: its gradient is 0
    flat[:, :dummy] = canvas.reshape(3, -1)
    saved = []
    for ch in chunks:
        i = ch.idx
        n = i.numel()
        cov, *parts = _coverage(p0[i], p1[i], wd[i], ch, parts=True)
        cov = cov.view(1, n, -1)
        at = ch.flat[None].expand(3, -1)
        old = flat.gather(1, at).view(3, n, -1)
        colour = col[i].t()[:, :, None]  # (3, n, 1), broadcast over the region
        flat.scatter_(1, at, (old + cov * (colour - old)).view(3, -1))
        saved.append((old, cov, parts))
    diff = flat[:, :dummy] - target.reshape(3, -1)
    loss = float(diff.square().mean())
    g = torch.zeros_like(flat)
    g[:, :dummy] = diff * (2.0 / (3 * h * w))
    grads = [torch.zeros_like(p0), torch.zeros_like(p1), torch.zeros_like(wd), torch.zeros_like(col)]
    for ch, (old, cov, parts) in zip(reversed(chunks), reversed(saved), strict=True):
        i = ch.idx
        colour = col[i].t()[:, :, None]
        at = ch.flat[None].expand(3, -1)
        g_new = g.gather(1, at).view(old.shape)  # g is 0 at the dummy pixel
        d_cov = ((colour - old) * g_new).sum(0).view(ch.shape)
        d_col = (cov * g_new).sum(2).t()
        g.scatter_(1, at, (g_new * (1 - cov)).view(3, -1))
        g[:, dummy] = 0
        q0, q1, qw = _geometry_grads(d_cov, *parts)
        grads[0].index_add_(0, i, q0)
        grads[1].index_add_(0, i, q1)
        grads[2].index_add_(0, i, qw)
        grads[3].index_add_(0, i, d_col)
    return loss, grads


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
    chunks = _chunks(boxes, h, w)
    # a stroke's segment keeps its reach (w / 2 + 1.5) inside its region, except across the
    # image's own edges (what it paints past them does not count)
    inf = torch.tensor(float("inf"))
    lo = torch.where(boxes[:, :2] > 0, boxes[:, :2].float(), -inf)
    hi = torch.where(boxes[:, 2:] < torch.tensor([h, w]), boxes[:, 2:].float() - 1, inf)
    max_width = wd + pad
    params = [p0, p1, wd, col]
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(
        [
            {"params": [p0, p1], "lr": lr_position},
            {"params": [wd], "lr": lr_width},
            {"params": [col], "lr": lr_color},
        ]
    )
    history = []
    for step in range(steps):
        loss, grads = loss_and_grads(p0, p1, wd, col, chunks, base, target)
        history.append(loss)
        for p, gr in zip(params, grads, strict=True):
            p.grad = gr
        opt.step()
        with torch.no_grad():
            col.clamp_(0.0, 1.0)
            wd.copy_(torch.minimum(wd.clamp(min=min_width), max_width))
            reach = wd[:, None] / 2 + 1.5
            for p in (p0, p1):
                p.copy_(torch.minimum(torch.maximum(p, lo + reach), hi - reach))
        if on_step is not None:
            on_step(step, loss, steps)
    refined = replace(strokes, p0=p0.detach(), p1=p1.detach(), width=wd.detach(), color=col.detach())
    if fixed:
        refined = StrokeList.concat([_part(whole, 0, fixed), refined], h, w, whole.brush)
    strokes = whole
    image = refined.render(start_canvas.clone())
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
