"""The greedy search painter over the whole image: batches of strokes over a grid of tiles.

Each step paints up to one stroke in each of many tiles of the image at once (``docs/painting.md``,
"The greedy search painter"):

1. **Stroke size.** One current size ``u`` (pixels) for the whole image. It starts at
   ``first * short side`` and only shrinks: after each step the geometric mean of the winning
   strokes' widths (candidates are drawn around ``u``, between ``u * widths[0]`` and
   ``u * widths[1]``) is compared with that of the candidates, and ``u`` follows the winners
   down. So the work moves to smaller strokes when, where the error is, smaller strokes lower it
   more than large ones: a small budget ends with large strokes covering the image, a large one
   in detail, and no fixed share of the budget goes to any size.
2. **Tiles.** The image is cut into square tiles (a grid with a random offset each step), each
   about half a stroke crop wide; a share of the tiles is drawn in proportion to the squared
   error under them, and a position in each in proportion to the squared error of its pixels.
3. **Candidates.** ``k`` random capsules around each position (width around ``u``, length up to
   ``length`` widths, any direction), each in its least-squares colour (no random colours: a kept
   stroke is never of a wrong colour), scored in closed form on the crop around the position,
   average-pooled by ``q`` so that the widest candidate is at most ``eval_width`` pooled pixels
   wide; then ``rounds`` rounds of ``refine`` perturbations of the best. The best is painted at
   full resolution if it lowers the loss.
4. **Order.** All strokes of a step are scored on the same canvas and drawn class by class of a
   3 x 3 colouring of the tiles: the crops of one class are disjoint, so its strokes commute and
   are rendered as one batch. The stroke list in order reproduces the painting exactly.

The default :class:`~paint_rl.render.media.TensorMedium` is painted in place through flat index copies
(no per-stroke Python work); any other medium through its ``draw`` and ``read``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from paint_rl.render.brushes import get_brush
from paint_rl.render.geometry import (
    capsule_distance,
    coverage_sums,
    least_squares_colour,
    loss_change,
    pixel_terms,
    stroke_box,
)
from paint_rl.render.raster import render_strokes

log = logging.getLogger(__name__)

__all__ = ["SearchConfig", "StrokeSearch"]


@dataclass
class SearchConfig:
    """Options of :class:`StrokeSearch`.

    The effort fields (``k``, ``refine``, ``rounds``, ``length``, ``eval_width``) left ``None``
    follow the budget (:meth:`resolved`): more search per stroke when strokes are few.

    Attributes:
        k: random candidates per stroke.
        refine: perturbations of the best candidate tried in each refinement round (0: none).
        rounds: refinement rounds (each halves the perturbations).
        first: the first stroke size, as a fraction of the image's short side.
        min_size: the size never shrinks below this many pixels.
        widths: candidate widths are ``u * exp(U(log widths[0], log widths[1]))``.
        length: candidate lengths are up to this many times their width.
        jitter: candidate centres lie within ``jitter * u`` of the drawn position.
        eval_width: candidates are scored on crops average-pooled by the smallest factor ``q``
            of 1, 2, 3, 4, 6, 8, 12, ... that makes the widest candidate at most this many
            pooled pixels wide.
        tiles: share of the tiles with error that get a stroke in one step.
        shrink: the most ``u`` shrinks in one step (a factor).
    """

    k: int | None = None
    refine: int | None = None
    rounds: int | None = None
    first: float = 1 / 8
    min_size: float = 1.5
    widths: tuple[float, float] = (0.5, 1.5)
    length: float | None = None
    jitter: float = 0.25
    eval_width: float | None = None
    tiles: float = 0.5
    shrink: float = 0.7

    #: the search effort with ``RICH_STROKES`` strokes or fewer, and ``LEAN_STROKES`` or more
    LEAN = {"k": 8, "refine": 8, "rounds": 1, "length": 2.0, "eval_width": 4.0}
    RICH = {"k": 32, "refine": 16, "rounds": 4, "length": 4.0, "eval_width": 6.0}
    RICH_STROKES, LEAN_STROKES = 5000, 20_000

    def resolved(self, strokes: int) -> SearchConfig:
        """A copy with the effort fields left ``None`` set from the budget: the rich settings up to
        5000 strokes, the lean ones from 20,000, interpolated in log scale between (the cost of a
        stroke barely depends on the image size, so the run's time stays bounded)."""
        span = math.log(self.LEAN_STROKES / self.RICH_STROKES)
        t = min(1.0, max(0.0, math.log(self.LEAN_STROKES / max(1, strokes)) / span))
        out = {}
        for key, lean in self.LEAN.items():
            value = getattr(self, key)
            if value is None:
                value = lean + t * (self.RICH[key] - lean)
                value = round(value) if isinstance(lean, int) else value
            out[key] = value
        return replace(self, **out)


#: pool factors: the next one at or above what the size needs (few changes of the pooled grids)
_POOLS = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128)


class _Grid:
    """A ``(C, H, W)`` image stored with a margin of ``m`` pixels on every side, so that a batch
    of equal-size crops reaching up to ``m`` pixels past the image is read with one
    ``index_select`` and written with one ``index_copy_`` (no clamping, no per-crop Python work)."""

    def __init__(self, image: Tensor, m: int):
        self.m = m
        self.buf = F.pad(image, (m, m, m, m)).contiguous()
        c, h, w = image.shape
        self.shape = (c, h, w)
        self.stride = w + 2 * m
        self.inner = self.buf[:, m : m + h, m : m + w]
        self._offsets: dict = {}  # (h, w) -> flat offsets of an h x w crop (the same every step)

    def index(self, origins: Tensor, h: int, w: int) -> tuple[Tensor, tuple[int, int, int]]:
        """Flat buffer indices of the ``h x w`` crops at ``origins`` (``(B, 2)``, image pixels)."""
        dev = origins.device
        start = (origins[:, 0] + self.m) * self.stride + origins[:, 1] + self.m  # (B,)
        offset = self._offsets.get((h, w, dev))
        if offset is None:
            offset = torch.arange(h, device=dev)[:, None] * self.stride + torch.arange(w, device=dev)[None]
            self._offsets[(h, w, dev)] = offset
        return (start[:, None, None] + offset).reshape(-1), (origins.shape[0], h, w)

    def read(self, where) -> Tensor:
        """``(B, C, h, w)`` crops at ``where = index(...)``."""
        index, shape = where
        c = self.buf.shape[0]
        return self.buf.view(c, -1).index_select(1, index).view(c, *shape).transpose(0, 1)

    def write(self, where, values: Tensor) -> None:
        """Write ``values`` ``(B, C, h, w)``; crops may overlap only where their values agree."""
        index, _ = where
        c = self.buf.shape[0]
        self.buf.view(c, -1).index_copy_(1, index, values.transpose(0, 1).reshape(c, -1))


class StrokeSearch:
    """Greedy stroke search on a medium (see the module docstring).

    Args:
        config: a :class:`SearchConfig`.
        alpha: stroke opacity.
        seed: seed of the search's ``torch.Generator`` (positions and candidates).
    """

    name = "greedy"

    def __init__(self, config: SearchConfig | None = None, *, alpha: float = 1.0, seed: int = 0):
        self.config = config or SearchConfig()
        self.alpha = float(alpha)
        self.seed = seed
        cfg = self.config.resolved(1)
        if cfg.k < 1 or cfg.refine < 0 or cfg.rounds < 0:
            raise ValueError(
                f"k must be >= 1, refine and rounds >= 0; got {cfg.k}, {cfg.refine}, {cfg.rounds}"
            )
        if not 0 < cfg.widths[0] <= cfg.widths[1]:
            raise ValueError(f"widths must satisfy 0 < lo <= hi, got {cfg.widths}")
        if not 0 < cfg.tiles <= 1:
            raise ValueError(f"tiles must lie in (0, 1], got {cfg.tiles}")

    # ------------------------------------------------------------------ public
    @torch.no_grad()
    def paint(
        self,
        target: Tensor,
        medium,
        strokes: int,
        *,
        on_step=None,
        stop_loss: float = 0.0,
        offset: tuple[int, int] = (0, 0),
        seams: tuple[bool, bool, bool, bool] = (False, False, False, False),
        effort: int | None = None,
        should_stop=None,
    ) -> dict:
        """Paint ``target`` (``(3, H, W)`` in [0, 1]) on ``medium`` with at most ``strokes`` strokes.

        ``on_step(p0, p1, width, color, size)`` is called after each batch of strokes drawn together
        (disjoint boxes; full-resolution pixels, in drawing order). Painting stops early when the L2 loss is at
        most ``stop_loss`` or no stroke lowers it at the smallest size.

        A strip of a larger image (:mod:`paint_rl.painter.strips`): ``offset`` is the ``(row, col)``
        of ``target``'s top-left pixel in the large image, and strokes are drawn and reported in
        the large image's pixels, so that they render there exactly as here; ``seams`` (top,
        bottom, left, right) are the sides shared with another strip, which no stroke may paint
        across. ``effort``: the budget the search effort follows (default ``strokes``).
        ``should_stop()``, if given, is asked before each step: painting ends once it is true.

        Returns ``{"strokes", "steps", "size"}`` (strokes drawn, steps, final stroke size).
        """
        cfg = self.cfg = self.config.resolved(strokes if effort is None else effort)
        self.offset = torch.tensor(offset, device=target.device)
        self.seams = tuple(bool(v) for v in seams)
        self.target = target.contiguous()
        self.medium = medium
        self.device = target.device
        _, self.h, self.w = target.shape
        self.generator = torch.Generator(device=self.device).manual_seed(self.seed)
        brush = getattr(medium, "brush", None)
        self.brush = brush if hasattr(brush, "coverage") else get_brush("round")
        from paint_rl.render.media import TensorMedium

        # The default medium is painted here, in a copy with margins, and written back at the
        # end; any other medium through its draw, read back into the copy.
        self.direct = isinstance(medium, TensorMedium)
        # The full-resolution grids' margin: the crops read from them when they serve as the
        # pooled grids (q = 1) reach past the image by half a crop, and a pooled region refreshed
        # at the coarsest q by up to q - 1 pixels past its bottom and right edges. Strokes are
        # drawn in regions inside the grid (_draw), so the first strokes' reach needs none.
        q0, _, _ = self._geometry(cfg.first * min(self.h, self.w))
        _, c1, _ = self._geometry(cfg.eval_width / cfg.widths[1])  # the widest size at q = 1
        m = max(c1 // 2 + 2, q0) + 1
        start = medium.read(0, 0, self.h, self.w).to(self.device)
        self.canvas = _Grid(start, m)
        self.tgt = _Grid(self.target, m)
        self.inside = _Grid(torch.ones(1, self.h, self.w, device=self.device), m)
        self.sq = _Grid((start - self.target).square().sum(0, keepdim=True), m)
        self._cache: dict = {}
        self.q = None
        self._stale = False
        size = cfg.first * min(self.h, self.w)
        count = steps = 0
        g0 = math.sqrt(cfg.widths[0] * cfg.widths[1])
        while count < strokes and self._above(stop_loss) and not (should_stop is not None and should_stop()):
            drawn, ratio, tried = self._step(size, strokes - count, on_step)
            log.debug("step %d: size %.1f, %d of %d drawn", steps, size, drawn, tried)
            steps += 1
            count += drawn
            if drawn == 0 and size <= cfg.min_size:
                break  # nothing improves at the smallest size
            factor = 1.0 if drawn == 0 else min(1.0, ratio / g0)
            if drawn < 0.25 * max(1, tried):
                factor = min(factor, 0.8)
            size = max(cfg.min_size, size * max(cfg.shrink, factor))
        if self.direct:
            medium.canvas.copy_(self.canvas.inner)
        return {"strokes": count, "steps": steps, "size": size}

    def loss(self) -> float:
        """The L2 loss (on [0, 1]) of the canvas."""
        if self._stale:  # the full-resolution error is not kept up to date at coarse scales
            sq = (self.canvas.inner - self.tgt.inner).square_().sum(0, keepdim=True)
            self.sq.inner.copy_(sq)
            self._stale = False
        return float(self.sq.buf.sum()) / (3 * self.h * self.w)

    def _above(self, threshold: float) -> bool:
        """Whether the loss is above ``threshold``; at coarse scales first from the pooled error,
        which is at most the loss (the error of block means)."""
        if threshold <= 0:
            return True
        if self._stale and float(self.pe.buf.sum()) / (3 * self.hq * self.wq) > threshold:
            return True
        return self.loss() > threshold

    # ------------------------------------------------------------------ pooled views
    def _geometry(self, size: float) -> tuple[int, int, int]:
        """Pool factor ``q``, pooled crop side ``c`` and pooled tile side for strokes of ``size``."""
        cfg = self.cfg
        wmax = size * cfg.widths[1]
        need = wmax / cfg.eval_width
        q = next(v for v in _POOLS if v >= need) if need <= _POOLS[-1] else math.ceil(need)
        # the farthest a candidate reaches from the position: jitter + half length + half width,
        # the anti-aliased edge and the bounding box's pad (full-res), one pooled pixel of rounding
        reach = (cfg.jitter * size + wmax * (cfg.length + 1) / 2 + 2.0) / q + 1.0
        c = 2 * math.ceil(reach) + 1
        return q, c, (c + 1) // 2

    def _pool(self, q: int) -> None:
        """Pooled canvas, target, inside mask and error grids (``pc``, ``pt``, ``pin``, ``pe``)
        at factor ``q``."""
        if self.q == q:
            return
        self.q = q
        if q == 1:
            self.loss()  # bring the full-resolution error up to date
            self.hq, self.wq = self.h, self.w
            self.pc, self.pt, self.pin, self.pe = self.canvas, self.tgt, self.inside, self.sq
            return
        hq, wq = -(-self.h // q), -(-self.w // q)
        self.hq, self.wq = hq, wq
        # the largest crop at this q: the widest candidate eval_width pooled pixels wide
        _, c_max, _ = self._geometry(self.cfg.eval_width * q / self.cfg.widths[1])
        m = c_max // 2 + 2
        pad = (0, wq * q - self.w, 0, hq * q - self.h)
        if q not in self._cache:
            ones = torch.ones(1, 1, self.h, self.w, device=self.device)
            inside = (F.avg_pool2d(F.pad(ones, pad), q)[0] > 0.999).float()
            self._cache[q] = (_Grid(F.avg_pool2d(F.pad(self.target, pad)[None], q)[0], m), _Grid(inside, m))
        self.pt, self.pin = self._cache[q]
        pc = F.avg_pool2d(F.pad(self.canvas.inner, pad)[None], q)[0]
        self.pc = _Grid(pc, m)
        self.pe = _Grid((pc - self.pt.inner).square_().sum(0, keepdim=True).mul_(self.pin.inner), m)

    def _tiles(self, tile: int) -> tuple[Tensor, Tensor, Tensor]:
        """Origins (pooled pixels) of the tiles of a grid with a random offset, the pooled error
        under each and each tile's class in a 3 x 3 colouring (the crops around positions in
        tiles of one class are disjoint)."""
        g = self.generator
        off = torch.randint(0, tile, (2,), generator=g, device=self.device).tolist()
        r = torch.arange(off[0] - tile, self.hq, tile, device=self.device)
        c = torch.arange(off[1] - tile, self.wq, tile, device=self.device)
        r, c = r[r + tile > 0], c[c + tile > 0]
        cls = (torch.arange(r.numel(), device=self.device) % 3)[:, None] * 3
        cls = cls + (torch.arange(c.numel(), device=self.device) % 3)[None]
        integral = F.pad(self.pe.inner[0].double().cumsum(0).cumsum(1), (1, 0, 1, 0))
        r0, r1 = r.clamp(0, self.hq), (r + tile).clamp(0, self.hq)
        c0, c1 = c.clamp(0, self.wq), (c + tile).clamp(0, self.wq)
        score = (
            integral[r1[:, None], c1[None]]
            - integral[r0[:, None], c1[None]]
            - integral[r1[:, None], c0[None]]
            + integral[r0[:, None], c0[None]]
        )
        origins = torch.stack(torch.broadcast_tensors(r[:, None], c[None]), -1).reshape(-1, 2)
        return origins, score.reshape(-1).float().clamp_min(0), cls.reshape(-1)

    # ------------------------------------------------------------------ one step
    def _step(self, size: float, room: int, on_step) -> tuple[int, float, int]:
        cfg = self.cfg
        dev = self.device
        q, c, tile = self._geometry(size)
        self._pool(q)
        origins, score, cls = self._tiles(tile)
        valid = int((score > 0).sum())
        if valid == 0:
            return 0, 0.0, 0
        n = max(1, min(room, valid, math.ceil(cfg.tiles * valid)))
        pick = torch.multinomial(score, n, replacement=False, generator=self.generator)
        origins, cls = origins[pick], cls[pick]
        # a position in each tile, in proportion to the pooled error of its pixels
        flat = self.pe.read(self.pe.index(origins, tile, tile))[:, 0].flatten(1)
        idx = torch.multinomial(flat + 1e-30, 1, generator=self.generator)[:, 0]
        ok = flat.gather(1, idx[:, None])[:, 0] > 0
        pos = (origins + torch.stack([idx // tile, idx % tile], 1))[ok]
        cls = cls[ok]
        n = pos.shape[0]
        if n == 0:
            return 0, 0.0, 0
        corner = pos - c // 2
        crops = self.pc.index(corner, c, c)
        x, t, inside = self.pc.read(crops), self.pt.read(crops), self.pin.read(crops)
        centre = (pos - corner).to(x.dtype)  # pooled coordinates in the crop
        jit = cfg.jitter * size / q
        wmin, wmax = size * cfg.widths[0] / q, size * cfg.widths[1] / q
        u = torch.rand((n, cfg.k, 5), generator=self.generator, device=dev)
        params = torch.stack(
            [
                centre[:, None, 0] + (2 * u[..., 0] - 1) * jit,
                centre[:, None, 1] + (2 * u[..., 1] - 1) * jit,
                wmin * (wmax / wmin) ** u[..., 2],  # width, log-uniform
                u[..., 3],  # length, in units of length * width
                math.pi * u[..., 4],  # direction
            ],
            -1,
        )
        sums = self._pixel_sums(x, t)  # shared by every scoring round of this step
        delta, colour = self._score(params, sums, inside)
        if any(self.seams):
            delta = torch.where(self._clear_of_seams(params, corner, q), delta, torch.zeros_like(delta))
        best = delta.argmin(1)
        ar = torch.arange(n, device=dev)
        top, top_delta, top_colour = params[ar, best], delta[ar, best], colour[ar, best]
        lo, hi = centre - jit, centre + jit  # where the crop holds the stroke
        for r in range(cfg.rounds if cfg.refine else 0):
            spread = 0.5 ** (r + 1)
            v = 2 * torch.rand((n, cfg.refine, 5), generator=self.generator, device=dev) - 1
            near = top[:, None].repeat(1, cfg.refine, 1)
            near[..., :2] += v[..., :2] * spread * near[..., 2:3]
            near[..., :2] = torch.minimum(torch.maximum(near[..., :2], lo[:, None]), hi[:, None])
            near[..., 2] = (near[..., 2] * torch.exp(spread * v[..., 2])).clamp(wmin, wmax)
            near[..., 3] = (near[..., 3] + spread * v[..., 3]).clamp(0.0, 1.0)
            near[..., 4] += 1.2 * spread * v[..., 4]
            d2, c2 = self._score(near, sums, inside)
            if any(self.seams):
                d2 = torch.where(self._clear_of_seams(near, corner, q), d2, torch.zeros_like(d2))
            b2 = d2.argmin(1)
            better = d2[ar, b2] < top_delta
            top = torch.where(better[:, None], near[ar, b2], top)
            top_colour = torch.where(better[:, None], c2[ar, b2], top_colour)
            top_delta = torch.where(better, d2[ar, b2], top_delta)
        keep = top_delta < 0
        drawn = int(keep.sum())
        if drawn == 0:
            return 0, 0.0, n
        # class by class (the strokes of one class are disjoint), in a fixed order
        top, top_colour, corner, cls = top[keep], top_colour[keep], corner[keep], cls[keep]
        order = torch.argsort(cls, stable=True)
        top, top_colour, corner, cls = top[order], top_colour[order], corner[order], cls[order]
        p0, p1, wd = self._segment(top)
        base = corner.to(p0.dtype)
        f0 = (base + p0 + 0.5) * q - 0.5
        f1 = (base + p1 + 0.5) * q - 0.5
        fw = wd * q
        boxes = stroke_box(f0, f1, fw, self.h, self.w, self.brush.margin(fw))
        bounds = torch.searchsorted(cls, torch.arange(10, device=dev)).tolist()
        # in the large image's pixels (a strip's strokes then render there exactly as here)
        g0, g1 = f0 + self.offset, f1 + self.offset
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            if b > a:
                self._draw(g0[a:b], g1[a:b], fw[a:b], top_colour[a:b], boxes[a:b], corner[a:b] * q, c * q)
                if on_step is not None:
                    on_step(g0[a:b], g1[a:b], fw[a:b], top_colour[a:b], size)
        self._refresh(boxes)
        return drawn, float(torch.exp(torch.log(fw / size).mean())), n

    def _draw(
        self, p0: Tensor, p1: Tensor, width: Tensor, color: Tensor, boxes: Tensor, corner: Tensor, side: int
    ):
        """Draw strokes (bounding ``boxes``) lying in disjoint crops (full-res top-left ``corner``,
        ``side`` pixels) as a few batches of similar box sizes."""
        if not self.direct:
            self.medium.draw(p0 - self.offset, p1 - self.offset, width, color, self.alpha)
            from paint_rl.render.media import read_windows

            for g in _groups(boxes):
                ext, origin = self._padded(boxes[g], self.h, self.w)
                # read after the draw: where the padded regions overlap they hold the same pixels
                where = self.canvas.index(origin, *ext)
                self.canvas.write(where, read_windows(self.medium, origin, *ext).to(self.device))
            return
        if not bool(((boxes[:, :2] >= corner) & (boxes[:, 2:] <= corner + side)).all()):
            # cannot happen with the crop geometry; stay exact anyway: one stroke at a time
            log.warning("stroke search: strokes reach past their crops; drawn one by one")
            groups = [torch.tensor([i]) for i in range(p0.shape[0])]
        else:
            groups = _groups(boxes)
        # where each stroke's region may lie: its own crop (crops of a class are disjoint, so the
        # regions of a batch are) within the canvas grid, the image and its margin; the
        # bookkeeping of a few dozen boxes is cheaper in numpy than in torch
        bx, cx, m = boxes.cpu().numpy(), corner.cpu().numpy(), self.canvas.m
        room_lo, room_hi = np.maximum(cx, -m), np.minimum(cx + side, (self.h + m, self.w + m))
        pending = [g.cpu().numpy() for g in groups]
        while pending:
            g = pending.pop(0)
            b = bx[g]
            ext = np.maximum((b[:, 2:] - b[:, :2]).max(0), 1)
            if g.size > 1:
                # a region of the group's size around each box, in the stroke's room
                fits = (room_hi[g] - room_lo[g] >= ext).all(1)
                if not fits.all():
                    # those with too little room for the group's size: a group of their own (its
                    # size their largest box), or one at a time where none of them would fit
                    if not fits.any():
                        pending += [g[i : i + 1] for i in range(g.size)]
                        continue
                    pending.append(g[~fits])
                    g, b = g[fits], b[fits]
                    ext = np.maximum((b[:, 2:] - b[:, :2]).max(0), 1)
                at = np.maximum(np.minimum(b[:, :2], room_hi[g] - ext), room_lo[g])
            else:
                at = b[:, :2]
            origin = torch.from_numpy(np.ascontiguousarray(at)).to(device=boxes.device, dtype=boxes.dtype)
            g = torch.from_numpy(g).to(boxes.device)
            where = self.canvas.index(origin, int(ext[0]), int(ext[1]))
            crops = self.canvas.read(where).contiguous()
            out = render_strokes(
                crops,
                p0[g],
                p1[g],
                width[g],
                color[g],
                self.alpha,
                brush=self.brush,
                origin=(origin + self.offset).to(crops.dtype),
            )
            self.canvas.write(where, out)

    @staticmethod
    def _padded(boxes: Tensor, h: int, w: int) -> tuple[tuple[int, int], Tensor]:
        """The group's largest box size and, for each box, the origin of a region of that size
        holding it, inside the ``h x w`` grid where the grid is large enough."""
        ext = (boxes[:, 2:] - boxes[:, :2]).amax(0).clamp_min(1)
        limit = torch.tensor([h, w], device=boxes.device) - ext
        origin = torch.minimum(boxes[:, :2], limit).clamp_min(torch.minimum(limit, torch.zeros_like(limit)))
        return (int(ext[0]), int(ext[1])), origin

    def _refresh(self, boxes: Tensor) -> None:
        """Recompute the squared error, and the pooled canvas and error, under ``boxes`` (after
        the step's strokes are drawn: where padded regions overlap they compute the same values)."""
        q = self.q
        for g in _groups(boxes):
            b = boxes[g]
            if q == 1:  # the pooled grids are the full-resolution ones
                ext, origin = self._padded(b, self.h, self.w)
                where = self.canvas.index(origin, *ext)
                canvas = self.canvas.read(where)
                sq = (
                    (canvas - self.tgt.read(where))
                    .square_()
                    .sum(1, keepdim=True)
                    .mul_(self.inside.read(where))
                )
                self.sq.write(where, sq)
                continue
            lo = torch.div(b[:, :2], q, rounding_mode="floor")
            hi = torch.div(b[:, 2:] + q - 1, q, rounding_mode="floor")
            (eh, ew), lo = self._padded(torch.cat([lo, hi], 1), self.hq, self.wq)
            pooled = F.avg_pool2d(self.canvas.read(self.canvas.index(lo * q, eh * q, ew * q)), q)
            self._stale = True
            at = self.pc.index(lo, eh, ew)
            self.pc.write(at, pooled)
            err = (pooled - self.pt.read(at)).square_().sum(1, keepdim=True).mul_(self.pin.read(at))
            self.pe.write(at, err)

    def _clear_of_seams(self, params: Tensor, corner: Tensor, q: int) -> Tensor:
        """Whether each candidate (``(n, k, 5)`` in the pooled crops at ``corner``) paints nothing
        beyond a seam: on every side that is a seam, the pixels past it (row or column ``-1``,
        ``h`` or ``w``) lie at least the brush's reach (:meth:`Brush.margin`, where its coverage
        ends) from the stroke's segment, with a little to spare for rounding. The strip's own edge
        pixels can still be fully covered."""
        p0, p1, wd = self._segment(params)
        base = corner[:, None].to(p0.dtype)
        f0, f1 = (base + p0 + 0.5) * q - 0.5, (base + p1 + 0.5) * q - 0.5
        reach = (self.brush.margin(wd * q) + 0.05)[..., None]
        lo, hi = torch.minimum(f0, f1) - reach, torch.maximum(f0, f1) + reach
        ok = torch.ones(params.shape[:2], dtype=torch.bool, device=params.device)
        top, bottom, left, right = self.seams
        if top:
            ok &= lo[..., 0] >= -1
        if bottom:
            ok &= hi[..., 0] <= self.h
        if left:
            ok &= lo[..., 1] >= -1
        if right:
            ok &= hi[..., 1] <= self.w
        return ok

    # ------------------------------------------------------------------ scoring
    def _segment(self, params: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        width = params[..., 2]
        length = params[..., 3] * self.cfg.length * width
        direction = torch.stack([params[..., 4].sin(), params[..., 4].cos()], -1)
        half = direction * (length / 2)[..., None]
        return params[..., :2] - half, params[..., :2] + half, width

    @staticmethod
    def _pixel_sums(x: Tensor, t: Tensor) -> tuple[Tensor, Tensor, int]:
        """Per-pixel terms of :meth:`_score`'s closed form on pooled crops ``x``, ``t``
        (``(n, 3, c, c)``): :func:`~paint_rl.render.geometry.pixel_terms` (``[d, d x]`` and
        ``[1, x, x^2]`` with ``d = x - t``, ``(n, 6, P)`` and ``(n, 7, P)``), and the crop side."""
        first, second = pixel_terms(x, t)
        return first, second, x.shape[-1]

    def _score(
        self, params: Tensor, sums: tuple[Tensor, Tensor, int], inside: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Loss change (sum of squares over the crop) and least-squares colour of the candidates
        ``params`` (``(n, k, 5)``) on the pooled crops whose :meth:`_pixel_sums` are ``sums``.

        For compositing ``x + a (colour - x)`` with coverage ``a`` the change is a closed form in
        pixel sums (as in :mod:`paint_rl.envs.greedy`); the colour minimising it is
        ``sum a (t - x + a x) / sum a^2``, clamped to [0, 1].
        """
        n, k, _ = params.shape
        first, second, c = sums
        p0, p1, width = self._segment(params)
        grid = torch.arange(c, device=params.device, dtype=params.dtype)
        dist = capsule_distance(p0.reshape(-1, 2), p1.reshape(-1, 2), grid.view(1, c, 1), grid.view(1, 1, c))
        cover = dist.neg_().add_(width.reshape(-1, 1, 1) / 2 + 0.5).clamp_(0.0, 1.0).view(n, k, c * c)
        a = cover.mul_(inside.view(n, 1, c * c))
        if self.alpha != 1.0:
            a = a * self.alpha
        pa, qa = coverage_sums(a, (first, second))
        colour = least_squares_colour(pa, qa)
        delta = loss_change(pa, qa, colour)
        return torch.where(qa[..., 0] > 0, delta, torch.zeros_like(delta)), colour


def _groups(boxes: Tensor, chunks: int = 4) -> list[Tensor]:
    """Indices of ``boxes`` in up to ``chunks`` groups of similar size (sorted by the larger side),
    so that padding each group's regions to its largest box wastes little."""
    n = boxes.shape[0]
    key = (boxes[:, 2:] - boxes[:, :2]).amax(1)
    order = torch.argsort(key)
    parts = max(1, min(chunks, n // 16))
    return [part for part in torch.tensor_split(order, parts) if part.numel()]
