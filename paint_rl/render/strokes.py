"""The ordered stroke list of a painting: storage, re-rendering, SVG and time-lapse.

A :class:`StrokeList` holds ``N`` strokes in painting order, in full-resolution pixels of an image
of ``height x width`` (``(row, col)`` coordinates, pixel ``(i, j)`` centred at ``(i, j)``, as in
:mod:`paint_rl.render.raster`). File formats (documented in ``docs/painting.md``):

* ``.npz`` (exact, compact): arrays ``p0``, ``p1`` ``(N, 2)`` float32, ``width`` ``(N,)`` float32,
  ``color`` ``(N, 3)`` float32 in [0, 1], ``alpha`` ``(N,)`` float32, ``scale`` ``(N,)`` int32, and
  ``meta``, a JSON string with ``format``, ``version``, ``height``, ``width`` and ``brush``;
* ``.json`` (readable): ``{"format": "paint_rl.render.strokes", "version": 1, "height", "width", "brush",
  "strokes": [{"p0": [r, c], "p1": [r, c], "width", "color": [r, g, b], "alpha", "scale"}, ...]}``.
  float32 values are written with enough digits to read back exactly.
"""

from __future__ import annotations

import itertools
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import torch
from torch import Tensor

from paint_rl.render.brushes import Brush, get_brush
from paint_rl.render.files import write_atomic, write_text_atomic
from paint_rl.render.images import to_uint8
from paint_rl.render.raster import draw_strokes

log = logging.getLogger(__name__)

__all__ = ["FORMAT", "StrokeList", "row_spans", "write_svg", "write_timelapse"]

FORMAT = "paint_rl.render.strokes"
VERSION = 1
#: per-stroke shape of each array
#: bits per channel of the colour -> palette lookup table of the time-lapse GIF
LUT_BITS = 5
_SHAPES = {"p0": (2,), "p1": (2,), "width": (), "color": (3,), "alpha": (), "scale": ()}


@dataclass
class StrokeList:
    """Strokes in painting order.

    Attributes:
        p0, p1: ``(N, 2)`` endpoints in full-resolution pixels, ``(row, col)``.
        width: ``(N,)`` diameters in pixels.
        color: ``(N, 3)`` RGB in [0, 1].
        alpha: ``(N,)`` opacities in [0, 1].
        scale: ``(N,)`` the window scale each stroke was painted at (full-resolution pixels per
            observation pixel; 1 = finest).
        height, width_px: the image size the coordinates refer to.
        brush: the brush name the strokes were rendered with.
    """

    p0: Tensor
    p1: Tensor
    width: Tensor
    color: Tensor
    alpha: Tensor
    scale: Tensor
    height: int
    width_px: int
    brush: str = "round"
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        n = self.p0.shape[0]
        shapes = {
            "p0": (self.p0, (n, 2)),
            "p1": (self.p1, (n, 2)),
            "width": (self.width, (n,)),
            "color": (self.color, (n, 3)),
            "alpha": (self.alpha, (n,)),
            "scale": (self.scale, (n,)),
        }
        for name, (t, shape) in shapes.items():
            if tuple(t.shape) != shape:
                raise ValueError(f"stroke list: {name} has shape {tuple(t.shape)}, expected {shape}")

    def __len__(self) -> int:
        return int(self.p0.shape[0])

    @classmethod
    def empty(cls, height: int, width: int, brush: str = "round") -> StrokeList:
        z = torch.zeros
        return cls(z(0, 2), z(0, 2), z(0), z(0, 3), z(0), z(0, dtype=torch.int32), height, width, brush)

    @classmethod
    def concat(cls, parts: list[StrokeList], height: int, width: int, brush: str = "round") -> StrokeList:
        """Join stroke lists in order (all on CPU)."""
        if not parts:
            return cls.empty(height, width, brush)
        cat = [torch.cat([getattr(p, k).cpu() for p in parts]) for k in StrokeList._tensor_fields()]
        return cls(*cat, height=height, width_px=width, brush=brush)

    @staticmethod
    def _tensor_fields() -> tuple[str, ...]:
        return ("p0", "p1", "width", "color", "alpha", "scale")

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write ``.npz`` or ``.json`` (by suffix), atomically: a crash leaves the old file or none."""
        path = Path(path)
        if path.suffix not in (".npz", ".json"):
            raise ValueError(f"{path}: stroke lists are saved as .npz or .json")
        meta = {"format": FORMAT, "version": VERSION, "height": self.height, "width": self.width_px}
        meta["brush"] = self.brush
        arrays = {k: getattr(self, k).detach().cpu().numpy() for k in self._tensor_fields()}
        if path.suffix == ".npz":
            return write_atomic(
                path,
                lambda f: np.savez_compressed(
                    f,
                    meta=np.array(json.dumps(meta)),
                    **{k: v.astype(np.int32 if k == "scale" else np.float32) for k, v in arrays.items()},
                ),
            )
        keys = self._tensor_fields()
        rows = zip(*(arrays[k].tolist() for k in keys), strict=True)
        strokes = [dict(zip(keys, row, strict=True)) for row in rows]
        return write_text_atomic(path, json.dumps({**meta, "strokes": strokes}))

    @classmethod
    def load(cls, path: str | Path) -> StrokeList:
        """Read a file written by :meth:`save`; raises ``ValueError`` on anything else."""
        path = Path(path)
        try:
            if path.suffix == ".npz":
                with np.load(path, allow_pickle=False) as z:
                    meta = json.loads(str(z["meta"]))
                    arrays = {k: torch.from_numpy(z[k].copy()) for k in cls._tensor_fields()}
            elif path.suffix == ".json":
                doc = json.loads(path.read_text())
                meta = doc
                n = len(doc["strokes"])
                arrays = {}
                for k, shape in _SHAPES.items():
                    dtype = torch.int32 if k == "scale" else torch.float32
                    values = [s[k] for s in doc["strokes"]]
                    arrays[k] = torch.tensor(values, dtype=dtype).reshape(n, *shape)
            else:
                raise ValueError("unknown suffix (expected .npz or .json)")
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise ValueError(f"{path}: not a paint_rl stroke list ({exc})") from exc
        if meta.get("format") != FORMAT:
            raise ValueError(f"{path}: not a paint_rl stroke list (format {meta.get('format')!r})")
        return cls(
            **arrays,
            height=int(meta["height"]),
            width_px=int(meta["width"]),
            brush=meta.get("brush", "round"),
        )

    # ------------------------------------------------------------------ rendering
    def render(
        self,
        canvas: Tensor | None = None,
        *,
        scale: float = 1.0,
        brush=None,
        start: int = 0,
        stop: int | None = None,
    ) -> Tensor:
        """Re-render strokes ``start:stop`` in order: on the CPU with a brush of
        :data:`BATCHED_BRUSHES`, many strokes at once (the pixels each may cover, composed layer by
        layer: the same pixels to the last bit as :func:`draw_strokes`, tested, in a fraction of
        the time); otherwise stroke by stroke with :func:`draw_strokes`.

        Args:
            canvas: ``(3, h, w)`` canvas painted in place; a white one of the image size times
                ``scale`` when ``None``.
            scale: resolution factor (``0.25`` renders a quarter-size preview).
            brush: brush instance or name (default: the list's own brush).
        """
        spec = brush if brush is not None else self.brush
        if isinstance(spec, str) and spec.startswith("mypaint"):
            # Not a tensor brush: replay on a fresh medium of that kind.
            from paint_rl.render.media import make_medium

            if canvas is not None or start != 0:
                raise ValueError(f"a {spec} stroke list is replayed whole, on a new canvas")
            medium = make_medium(spec, round(self.height * scale), round(self.width_px * scale))
            self.draw_on(medium, scale=scale, start=start, stop=stop)
            return medium.image()
        if canvas is None:
            h, w = round(self.height * scale), round(self.width_px * scale)
            canvas = torch.ones(3, h, w)
        sl = slice(start, stop)
        p0, p1, width = _scaled(self, sl, scale)
        dev = canvas.device
        if dev.type == "cpu" and isinstance(spec, str) and spec in BATCHED_BRUSHES:
            _, h, w = canvas.shape
            flat = canvas.permute(1, 2, 0).reshape(-1, 3).contiguous()
            for _ in _compose_runs(
                flat, (h, w), p0, p1, width, self.color[sl], self.alpha[sl], get_brush(spec), max(1, len(p0))
            ):
                pass
            return canvas.copy_(flat.view(h, w, 3).permute(2, 0, 1))
        return draw_strokes(
            canvas,
            p0.to(dev, canvas.dtype),
            p1.to(dev, canvas.dtype),
            width.to(dev, canvas.dtype),
            self.color[sl].to(dev, canvas.dtype),
            self.alpha[sl].to(dev, canvas.dtype),
            brush=get_brush(spec),
        )

    def draw_on(self, medium, *, scale: float = 1.0, start: int = 0, stop: int | None = None) -> None:
        """Replay strokes ``start:stop`` on a medium (``draw(p0, p1, width, color, alpha)``)."""
        sl = slice(start, stop)
        p0, p1, width = _scaled(self, sl, scale)
        medium.draw(p0, p1, width, self.color[sl], self.alpha[sl])


def _scaled(strokes: StrokeList, sl: slice, scale: float) -> tuple[Tensor, Tensor, Tensor]:
    p0, p1, width = strokes.p0[sl], strokes.p1[sl], strokes.width[sl]
    if scale != 1.0:
        # Pixel centres: full-res coordinate x maps to (x + 0.5) * scale - 0.5.
        p0 = (p0 + 0.5) * scale - 0.5
        p1 = (p1 + 0.5) * scale - 0.5
        width = width * scale
    return p0, p1, width


def write_svg(strokes: StrokeList, path: str | Path, *, background: str = "#ffffff") -> Path:
    """An SVG with one round-capped ``<line>`` per stroke, in painting order.

    The ``viewBox`` is the image size in pixels, so the drawing scales to any resolution. Pixel
    ``(i, j)`` of the renderer is the unit square centred at ``(i, j)``, i.e. SVG ``x = j + 0.5``,
    ``y = i + 0.5``.
    """
    path = Path(path)
    h, w = strokes.height, strokes.width_px
    p0 = strokes.p0.detach().cpu().double().numpy() + 0.5
    p1 = strokes.p1.detach().cpu().double().numpy() + 0.5
    widths = strokes.width.detach().cpu().double().numpy()
    rgb = np.round(strokes.color.detach().cpu().double().clamp(0, 1).numpy() * 255).astype(int)
    alpha = strokes.alpha.detach().cpu().double().numpy()
    # one %-format over all the lines (C-level formatting, a few times faster than a loop)
    values = itertools.chain.from_iterable(
        zip(
            p0[:, 1].tolist(),
            p0[:, 0].tolist(),
            p1[:, 1].tolist(),
            p1[:, 0].tolist(),
            ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).tolist(),
            widths.tolist(),
            alpha.tolist(),
            strict=True,
        )
    )
    lines = (_SVG_LINE * len(strokes)) % tuple(values)
    text = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}" height="{h}" '
        f'viewBox="0 0 {w} {h}">\n'
        f'<rect x="0" y="0" width="{w}" height="{h}" fill={quoteattr(background)}/>\n'
        '<g fill="none" stroke-linecap="round">\n'
        f"{lines}</g>\n</svg>\n"
    )
    return write_text_atomic(path, text)


_SVG_LINE = '<line x1="%.3f" y1="%.3f" x2="%.3f" y2="%.3f" stroke="#%06x" stroke-width="%.3f" stroke-opacity="%.4f"/>\n'


def write_timelapse(
    strokes: StrokeList,
    path: str | Path,
    *,
    frames: int = 60,
    max_side: int = 320,
    duration_ms: int = 80,
    final_hold: int = 10,
    colors: int = 255,
    brush=None,
    runs=None,
) -> Path:
    """A time-lapse made by replaying the strokes on a small canvas: a GIF, or an MP4 when
    ``path`` ends in ``.mp4`` (needs the optional PyAV package, ``pip install av``).

    The canvas is at most ``max_side`` pixels on its long side and a frame is taken every
    ``ceil(N / frames)`` strokes; the frames are the pixels :meth:`StrokeList.render` gives at that
    size (the replay composes each frame's strokes pixel by pixel in painting order, see
    :func:`_compose`). GIF frames share one palette of at most ``colors`` colours (at most 255: of
    the last frame, with white), applied through a lookup table; the index after the palette's
    colours is transparent, and each frame after the first holds only the pixels whose colour
    changed since the frame before (the others are transparent, and show the frame before), which
    makes the file several times smaller and faster to encode. Memory is about
    ``frames * max_side**2`` bytes whatever the image size and stroke count. The last frame
    is shown ``final_hold`` frames longer. ``runs`` (the painter's batches) is accepted for
    compatibility and not needed.
    """
    from PIL import Image

    path = Path(path)
    if path.suffix.lower() == ".mp4":
        images = list(_replay_frames(strokes, frames, max_side, brush))
        return _write_mp4(images, path, duration_ms, final_hold)
    (h, w), steps = _replay(strokes, frames, max_side, brush)
    changes = []  # per frame: (pixels that may have changed, their 8-bit colours)
    for flat, touched in steps:
        if touched is None:
            touched = torch.arange(h * w)
        changes.append((touched, to_uint8(flat.index_select(0, touched))))
    last = _hwc8(flat, h, w)
    palette = _palette(last, min(colors, 255))
    clear = len(palette)  # the transparent index: "as in the frame before"
    keys = [_lut_key(rgb) for _, rgb in changes]
    lut = _palette_lut(
        palette, torch.bincount(torch.cat(keys), minlength=1 << (3 * LUT_BITS)).nonzero()[:, 0]
    )
    pictures, previous = [], None
    flat_palette = palette.reshape(-1).tolist()
    for (touched, _), key in zip(changes, keys, strict=True):
        index = lut.index_select(0, key)
        if previous is None:  # the first frame: every pixel
            frame = torch.full((h * w,), clear, dtype=torch.uint8).index_copy_(0, touched, index)
            previous = frame.clone()
        else:  # the pixels whose index changed; the others are transparent
            frame = torch.full((h * w,), clear, dtype=torch.uint8)
            moved = (previous.index_select(0, touched) != index).nonzero().squeeze(1)
            touched, index = touched.index_select(0, moved), index.index_select(0, moved)
            frame.index_copy_(0, touched, index)
            previous.index_copy_(0, touched, index)
        picture = Image.fromarray(frame.view(h, w).numpy(), "P")
        picture.putpalette(flat_palette)
        pictures.append(picture)
    durations = [duration_ms] * len(pictures)
    durations[-1] = duration_ms * (1 + max(0, final_hold))
    pictures[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=pictures[1:],
        duration=durations,
        loop=0,
        optimize=False,
        transparency=clear,
        disposal=1,  # keep each frame under the next (whose transparent pixels show it)
    )
    return path


def _replay_frames(strokes: StrokeList, frames: int, max_side: int, brush=None, runs=None):
    """``uint8`` ``(h, w, 3)`` frames: the blank canvas, then one every ``ceil(N / frames)`` strokes
    (``runs`` is accepted for compatibility and ignored)."""
    (h, w), steps = _replay(strokes, frames, max_side, brush)
    mirror = None
    for flat, touched in steps:
        if mirror is None or touched is None:
            mirror = to_uint8(flat)
        else:
            mirror.index_copy_(0, touched, to_uint8(flat.index_select(0, touched)))
        yield mirror.view(h, w, 3).numpy().copy()


def _replay(strokes: StrokeList, frames: int, max_side: int, brush=None):
    """The replay behind the time-lapse: ``((h, w), steps)``.

    ``steps`` yields ``(canvas, touched)`` for the blank canvas and after every ``ceil(N / frames)``
    strokes: ``canvas`` is the ``(h * w, 3)`` float canvas, pixel-major (the live canvas: read it
    before the next step), ``touched`` the int64 indices of the pixels painted since the step
    before (in order), or ``None`` for every pixel (the first step, or a medium that is not a
    tensor medium).
    """
    n = len(strokes)
    scale = min(1.0, max_side / max(strokes.height, strokes.width_px))
    from paint_rl.render.media import TensorMedium, make_medium

    spec = brush if brush is not None else strokes.brush
    size = (max(1, round(strokes.height * scale)), max(1, round(strokes.width_px * scale)))
    medium = make_medium(spec, *size) if isinstance(spec, str) else TensorMedium(*size, brush=spec)
    every = max(1, -(-n // max(1, frames)))

    def pixels(image: Tensor) -> Tensor:
        return image.permute(1, 2, 0).reshape(-1, 3).contiguous()

    def medium_steps():
        yield pixels(medium.image()), None
        for start in range(0, n, every):
            strokes.draw_on(medium, scale=scale, start=start, stop=min(n, start + every))
            yield pixels(medium.image()), None

    def tensor_steps():
        flat = pixels(medium.canvas)
        yield flat, None
        p0, p1, width = _scaled(strokes, slice(None), scale)
        for touched in _compose_runs(
            flat, size, p0, p1, width, strokes.color, strokes.alpha, medium.brush, every
        ):
            yield flat, touched

    steps = tensor_steps() if isinstance(medium, TensorMedium) else medium_steps()
    return size, steps


#: brushes whose batched replay gives :func:`draw_strokes`' pixels to the last bit (tested; the
#: others differ in the last bits of some pixels, so they keep the stroke-by-stroke renderer)
BATCHED_BRUSHES = frozenset({"round", "soft"})
#: (stroke, pixel) samples the replays compose at once (bounds their temporaries)
_CHUNK = 1 << 15
_FAR = 1e9  # "unbounded" in span arithmetic


def _compose_runs(flat: Tensor, size: tuple[int, int], p0, p1, width, color, alpha, pen, every: int):
    """Paint strokes in order into ``flat``, a pixel-major ``(h * w, 3)`` canvas, in batches
    (:func:`_compose`); after every ``every`` strokes (and the last), yield the indices of the
    pixels painted since the last yield."""
    n = p0.shape[0]
    if n == 0:
        return
    h, w = size
    dt = flat.dtype
    p0, p1, width = p0.to(dt), p1.to(dt), width.to(dt)
    params = torch.cat([p0, p1, width[:, None]], 1)
    color, alpha = color.to(dt), alpha.to(dt)
    # plain alpha blending of opaque strokes: one lerp per layer, as Brush.composite does it
    plain = type(pen).composite is Brush.composite and bool((alpha == 1).all())
    sid, row, col0, count = row_spans(p0, p1, pen.margin(width).to(dt), h, w)
    per_stroke = torch.zeros(n, dtype=torch.long).index_add_(0, sid, count)
    first_span = torch.cat([torch.zeros(1, dtype=torch.long), torch.bincount(sid, minlength=n).cumsum(0)])
    # chunks of about _CHUNK samples (a new one where the running count inside a run's strokes
    # passes a multiple of _CHUNK), never across runs
    before = per_stroke.cumsum(0) - per_stroke
    run = torch.arange(n) // every
    block = (before - before.index_select(0, run * every)) // _CHUNK
    cut = torch.ones(n, dtype=torch.bool)
    cut[1:] = (run[1:] != run[:-1]) | (block[1:] != block[:-1])
    cuts = [*cut.nonzero().squeeze(1).tolist(), n]
    first_span = first_span.tolist()
    rank = torch.empty(h * w, dtype=torch.long)
    dirty = torch.zeros(h * w, dtype=torch.bool)
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        spans = slice(first_span[a], first_span[b])
        part = (sid[spans] - a, row[spans], col0[spans], count[spans])
        _compose(flat, w, params[a:b], color[a:b], alpha[a:b], part, pen, plain, rank, dirty)
        if b % every == 0 or b == n:
            yield dirty.nonzero().squeeze(1)
            dirty.zero_()


def _hwc8(flat: Tensor, h: int, w: int) -> np.ndarray:
    """A pixel-major ``(h * w, 3)`` canvas as :func:`to_hwc8` gives it."""
    return to_uint8(flat).view(h, w, 3).numpy()


def row_spans(p0: Tensor, p1: Tensor, reach: Tensor, h: int, w: int):
    """The pixels within ``reach`` of each segment (where its brush may paint), row by row.

    Returns ``(stroke, row, col0, count)``, one entry per non-empty row span, in stroke order: pixel
    columns ``col0 .. col0 + count - 1`` of pixel row ``row`` (rows and first columns as floats).
    The span of a row is the row's chord of the capsule of radius ``reach`` (the union of the
    two end discs and the band between them), widened by a small tolerance so that it holds every
    pixel the brush covers; a few pixels of zero coverage are harmless (compositing leaves them as
    they are).
    """
    n = p0.shape[0]
    reach = reach + (1e-3 + 1e-6 * max(h, w))
    rlo = (torch.minimum(p0[:, 0], p1[:, 0]) - reach).ceil().clamp_min(0)
    rhi = (torch.maximum(p0[:, 0], p1[:, 0]) + reach).floor().clamp_max(h - 1)
    rows = (rhi - rlo + 1).clamp_min(0).long()
    sid = torch.repeat_interleave(torch.arange(n), rows)
    within = torch.arange(sid.shape[0]) - (rows.cumsum(0) - rows).index_select(0, sid)
    y = rlo.index_select(0, sid) + within.to(p0.dtype)
    a, b, r = p0.index_select(0, sid), p1.index_select(0, sid), reach.index_select(0, sid)
    lo, hi = torch.full_like(y, _FAR), torch.full_like(y, -_FAR)
    for end in (a, b):  # the end discs
        half2 = r * r - (y - end[:, 0]).square()
        hit = half2 >= 0
        half = half2.clamp_min(0).sqrt()
        lo = torch.where(hit, torch.minimum(lo, end[:, 1] - half), lo)
        hi = torch.where(hit, torch.maximum(hi, end[:, 1] + half), hi)
    # the band: 0 <= u <= length along the segment, |v| <= reach across it, both linear in the column x
    d = b - a
    length = torch.linalg.vector_norm(d, dim=1)
    seg = length > 1e-6
    ls = torch.where(seg, length, 1.0)
    dy = y - a[:, 0]
    u0, u1 = _interval((dy * d[:, 0] - a[:, 1] * d[:, 1]) / ls, d[:, 1] / ls, 0.0, length)
    v0, v1 = _interval((-a[:, 1] * d[:, 0] - dy * d[:, 1]) / ls, d[:, 0] / ls, -r, r)
    x0, x1 = torch.maximum(u0, v0), torch.minimum(u1, v1)
    hit = seg & (x0 <= x1)
    lo = torch.where(hit, torch.minimum(lo, x0), lo)
    hi = torch.where(hit, torch.maximum(hi, x1), hi)
    col0 = lo.ceil().clamp_min(0)
    count = (hi.floor().clamp_max(w - 1) + 1 - col0).clamp_min(0).long()
    keep = (count > 0).nonzero().squeeze(1)
    return sid[keep], y[keep], col0[keep], count[keep]


def _interval(offset: Tensor, slope: Tensor, lo, hi) -> tuple[Tensor, Tensor]:
    """The ``x`` with ``lo <= offset + slope * x <= hi``, as ``(x0, x1)`` (empty where ``x0 > x1``)."""
    level = slope.abs() < 1e-9
    s = torch.where(level, 1.0, slope)
    x0, x1 = (lo - offset) / s, (hi - offset) / s
    x0, x1 = torch.minimum(x0, x1), torch.maximum(x0, x1)
    inside = (offset >= lo) & (offset <= hi)
    x0 = torch.where(level, torch.where(inside, -_FAR, _FAR), x0)
    x1 = torch.where(level, torch.where(inside, _FAR, -_FAR), x1)
    return x0, x1


def _compose(
    flat: Tensor, w: int, params, color, alpha, spans, brush, plain: bool, rank: Tensor, dirty: Tensor
):
    """Paint strokes in order into ``flat``, a pixel-major ``(H * W, 3)`` canvas of width ``w``,
    and mark the pixels painted in ``dirty`` (``(H * W,)`` bool).

    ``params``: ``(n, 5)`` endpoints and width; ``spans``: their :func:`row_spans` (strokes
    numbered from 0). Every (stroke, pixel of its spans) pair is a sample: the brush's coverage
    is computed for all samples at once. Then layer ``k`` (each pixel's ``k``-th stroke in
    painting order, found by a minimum over the strokes left at each pixel) touches a pixel at most
    once: one gather, one composite, one scatter. The layers in turn give every pixel its strokes
    in painting order with the same arithmetic as :func:`draw_strokes`, so the result is the same.
    ``rank``: an ``(H * W,)`` int64 scratch buffer.
    """
    sid, row, col0, count = spans
    n = params.shape[0]
    total = int(count.sum())
    if total == 0:
        return
    span = torch.repeat_interleave(torch.arange(count.shape[0]), count, output_size=total)
    first = count.cumsum(0) - count  # each span's first sample
    pix = torch.arange(total).sub_((first - row.long() * w - col0.long()).index_select(0, span))
    # floats count exactly up to 2**24
    exact = torch.float32 if total < 1 << 24 else torch.float64
    cols = (
        torch.arange(total, dtype=exact).add_((col0 - first).to(exact).index_select(0, span)).to(col0.dtype)
    )
    table = torch.cat([row[None], params.index_select(0, sid).T]).index_select(1, span)
    stroke = sid.index_select(0, span)
    dt = flat.dtype
    cov = brush.coverage(
        table[1:3].T, table[3:5].T, table[5], table[0].view(-1, 1, 1), cols.view(-1, 1, 1)
    ).view(-1)
    dirty.index_fill_(0, pix, True)
    rgb = color.index_select(0, stroke)
    opacity = None if plain else alpha.index_select(0, stroke)
    while True:
        rank.fill_(n)
        rank.scatter_reduce_(0, pix, stroke, "amin")
        first = rank.index_select(0, pix) == stroke  # the earliest stroke left at its pixel
        if bool(first.all()):
            px, cv, cl, op = pix, cov, rgb, opacity
        else:
            sel = first.nonzero().squeeze(1)
            px, cv, cl = pix.index_select(0, sel), cov.index_select(0, sel), rgb.index_select(0, sel)
            op = None if opacity is None else opacity.index_select(0, sel)
        k = px.shape[0]
        under = flat.index_select(0, px)
        if plain:
            out = torch.lerp(under, cl, cv[:, None])
        else:
            out = brush.composite(under.view(k, 3, 1, 1), cv.view(k, 1, 1), cl, op).view(k, 3)
        flat.index_copy_(0, px, out.to(dt))
        if px is pix:
            return
        rest = (~first).nonzero().squeeze(1)
        pix, stroke, cov, rgb = (t.index_select(0, rest) for t in (pix, stroke, cov, rgb))
        if opacity is not None:
            opacity = opacity.index_select(0, rest)


def _palette(frame: np.ndarray, colors: int) -> np.ndarray:
    """``(n, 3)`` uint8 palette: an octree quantisation of ``frame`` plus white (the blank canvas)."""
    from PIL import Image

    colors = max(2, min(256, colors))
    step = max(1, int((frame.shape[0] * frame.shape[1] / 40_000) ** 0.5))  # about 40k pixels suffice
    sample = np.ascontiguousarray(frame[::step, ::step])
    quant = Image.fromarray(sample, "RGB").quantize(colors=colors - 1, method=Image.Quantize.FASTOCTREE)
    used = len(quant.getcolors(256) or []) or colors - 1
    pal = np.asarray(quant.getpalette()[: 3 * used], dtype=np.uint8).reshape(-1, 3)
    return np.concatenate([pal, np.full((1, 3), 255, np.uint8)])


def _lut_key(rgb: Tensor) -> Tensor:
    """``(k, 3)`` uint8 colours as indices of the palette lookup table (``LUT_BITS`` per channel)."""
    q = (rgb >> (8 - LUT_BITS)).to(torch.int16 if 3 * LUT_BITS < 16 else torch.int32)
    return q[:, 0].mul(1 << (2 * LUT_BITS)).add_(q[:, 1], alpha=1 << LUT_BITS).add_(q[:, 2]).long()


def _palette_lut(palette: np.ndarray, keys: Tensor | None = None, bits: int = LUT_BITS) -> Tensor:
    """Nearest palette index (uint8) of every colour quantised to ``bits`` bits per channel,
    indexed by :func:`_lut_key`; only the entries ``keys`` are filled when given (the rest are 0)."""
    levels = 1 << bits
    if keys is None:
        keys = torch.arange(levels**3)
    q = torch.stack([keys >> (2 * bits), (keys >> bits) & (levels - 1), keys & (levels - 1)], 1)
    centres = (q.to(torch.float32) + 0.5) * (256 / levels)
    pal = torch.from_numpy(palette).float()
    lut = torch.zeros(levels**3, dtype=torch.uint8)
    lut[keys] = torch.cdist(centres, pal).argmin(1).to(torch.uint8)
    return lut


def _write_mp4(frames: list[np.ndarray], path: Path, duration_ms: int, final_hold: int) -> Path:
    try:
        import av
    except ImportError as exc:
        raise ValueError("an MP4 time-lapse needs PyAV: pip install av (or paint_rl[video])") from exc
    from fractions import Fraction

    h, w = frames[0].shape[:2]
    # yuv420p needs even sides: pad with white
    eh, ew = h + h % 2, w + w % 2
    fps = Fraction(1000, max(1, duration_ms))
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4", rate=fps)
        stream.width, stream.height, stream.pix_fmt = ew, eh, "yuv420p"
        for frame in frames + [frames[-1]] * max(0, final_hold):
            if (eh, ew) != (h, w):
                padded = np.full((eh, ew, 3), 255, np.uint8)
                padded[:h, :w] = frame
                frame = padded
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path
