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

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import torch
from torch import Tensor

from paint_rl.render.brushes import get_brush
from paint_rl.render.images import to_hwc8
from paint_rl.render.raster import draw_strokes

log = logging.getLogger(__name__)

__all__ = ["FORMAT", "StrokeList", "write_svg", "write_timelapse"]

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
        """Write ``.npz`` or ``.json`` (by suffix)."""
        path = Path(path)
        meta = {"format": FORMAT, "version": VERSION, "height": self.height, "width": self.width_px}
        meta["brush"] = self.brush
        arrays = {k: getattr(self, k).detach().cpu().numpy() for k in self._tensor_fields()}
        if path.suffix == ".npz":
            with path.open("wb") as f:
                np.savez_compressed(
                    f,
                    meta=np.array(json.dumps(meta)),
                    **{k: v.astype(np.int32 if k == "scale" else np.float32) for k, v in arrays.items()},
                )
        elif path.suffix == ".json":
            keys = self._tensor_fields()
            rows = zip(*(arrays[k].tolist() for k in keys), strict=True)
            strokes = [dict(zip(keys, row, strict=True)) for row in rows]
            path.write_text(json.dumps({**meta, "strokes": strokes}))
        else:
            raise ValueError(f"{path}: stroke lists are saved as .npz or .json")
        return path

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
        """Re-render strokes ``start:stop`` in order (bounding boxes only) with :func:`draw_strokes`.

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
    with path.open("w", encoding="utf-8") as f:
        f.write('<?xml version="1.0" encoding="UTF-8"?>\n')
        f.write(
            f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}" height="{h}" '
            f'viewBox="0 0 {w} {h}">\n'
        )
        f.write(f'<rect x="0" y="0" width="{w}" height="{h}" fill={quoteattr(background)}/>\n')
        f.write('<g fill="none" stroke-linecap="round">\n')
        for i in range(len(strokes)):
            r, g, b = rgb[i]
            f.write(
                f'<line x1="{p0[i, 1]:.3f}" y1="{p0[i, 0]:.3f}" x2="{p1[i, 1]:.3f}" y2="{p1[i, 0]:.3f}" '
                f'stroke="#{r:02x}{g:02x}{b:02x}" stroke-width="{widths[i]:.3f}" '
                f'stroke-opacity="{alpha[i]:.4f}"/>\n'
            )
        f.write("</g>\n</svg>\n")
    return path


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
    ``ceil(N / frames)`` strokes. The strokes are replayed incrementally at that size, runs of
    strokes with pairwise disjoint boxes (a painter's batch steps) in one batched render each.
    GIF frames share one palette of ``colors`` colours (of the last frame, with white),
    applied through a lookup table, so memory is bounded by ``frames * max_side**2`` bytes
    whatever the image size and stroke count. The last frame is shown ``final_hold`` frames longer.
    ``runs``: indices where the painter's batches start (:attr:`paint_rl.painter.painter.PaintResult.batches`),
    a hint that saves searching for the runs.
    """
    path = Path(path)
    images = list(_replay_frames(strokes, frames, max_side, brush, runs))
    if path.suffix.lower() == ".mp4":
        return _write_mp4(images, path, duration_ms, final_hold)
    palette = _palette(images[-1], colors)
    lut = _palette_lut(palette)
    pictures = [_indexed(frame, lut, palette) for frame in images]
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
    )
    return path


def _replay_frames(strokes: StrokeList, frames: int, max_side: int, brush=None, runs=None):
    """``uint8`` ``(h, w, 3)`` frames: the blank canvas, then one every ``ceil(N / frames)`` strokes."""
    n = len(strokes)
    scale = min(1.0, max_side / max(strokes.height, strokes.width_px))
    from paint_rl.render.media import TensorMedium, make_medium

    spec = brush if brush is not None else strokes.brush
    size = (max(1, round(strokes.height * scale)), max(1, round(strokes.width_px * scale)))
    medium = make_medium(spec, *size) if isinstance(spec, str) else TensorMedium(*size, brush=spec)
    every = max(1, -(-n // max(1, frames)))
    yield to_hwc8(medium.image())
    if n == 0:
        return
    p0, p1, width = _scaled(strokes, slice(None), scale)
    if not isinstance(medium, TensorMedium):
        for start in range(0, n, every):
            strokes.draw_on(medium, scale=scale, start=start, stop=min(n, start + every))
            yield to_hwc8(medium.image())
        return
    brush = medium.brush
    cuts = _disjoint_runs(p0, p1, width, brush, *size, hints=runs)
    canvas = medium.canvas
    for start in range(0, n, every):
        stop = min(n, start + every)
        bounds = [start, *(c for c in cuts if start < c < stop), stop]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            _draw_disjoint(
                canvas, p0[a:b], p1[a:b], width[a:b], strokes.color[a:b], strokes.alpha[a:b], brush
            )
        yield to_hwc8(canvas)


def _draw_disjoint(
    canvas: Tensor, p0: Tensor, p1: Tensor, width: Tensor, color: Tensor, alpha: Tensor, brush
):
    """Paint strokes whose boxes are pairwise disjoint into ``canvas`` (``(3, H, W)``) in one
    batch: regions of the largest box's size, written back only where a stroke covers a pixel
    (elsewhere compositing leaves the canvas as it is), so the result equals painting them in order."""
    from paint_rl.render.geometry import stroke_box

    _, h, w = canvas.shape
    boxes = stroke_box(p0, p1, width, h, w, brush.margin(width))
    ext = (boxes[:, 2:] - boxes[:, :2]).amax(0).clamp_min(1)
    bh, bw = min(h, int(ext[0])), min(w, int(ext[1]))
    # regions of the common size holding each box, inside the canvas
    origin = torch.minimum(boxes[:, :2], torch.tensor([h - bh, w - bw]))
    rows = (origin[:, :1] + torch.arange(bh))[:, :, None]
    cols = (origin[:, 1:] + torch.arange(bw))[:, None, :]
    index = (rows * w + cols).reshape(-1)
    flat = canvas.view(3, -1)
    crops = flat.index_select(1, index).view(3, -1, bh, bw).transpose(0, 1)
    coverage = brush.coverage(p0, p1, width, rows.to(canvas.dtype), cols.to(canvas.dtype))
    out = brush.composite(crops, coverage, color, alpha)
    mask = (coverage > 0).reshape(-1)
    flat.index_copy_(1, index[mask], out.transpose(0, 1).reshape(3, -1)[:, mask])


def _disjoint_runs(p0: Tensor, p1: Tensor, width: Tensor, brush, h: int, w: int, hints=None) -> list[int]:
    """Indices where the stroke sequence is cut into runs of strokes whose boxes are pairwise
    disjoint (each run can be rendered as one batch with the same result as in order).

    ``hints``: indices where runs are expected to start (a painter's batches); the sequence is
    cut there, and wherever a box overlaps an earlier box of its run (checked pairwise within
    each segment, so without hints segments of at most 256 strokes are tried).
    """
    from paint_rl.render.geometry import stroke_box

    boxes = stroke_box(p0, p1, width, h, w, brush.margin(width))
    n = boxes.shape[0]
    starts = sorted({0, *(int(i) for i in hints if 0 < i < n)}) if hints is not None else range(0, n, 256)
    ends = [*list(starts)[1:], n]
    cuts = []
    for a, b in zip(starts, ends, strict=True):
        if a > 0:
            cuts.append(a)
        while b - a > 1:
            r0, c0, r1, c1 = boxes[a:b].unbind(1)
            hit = (r0[:, None] < r1[None]) & (r0[None] < r1[:, None]) & (c0[:, None] < c1[None])
            hit &= c0[None] < c1[:, None]
            hit = torch.tril(hit, diagonal=-1).any(1)  # overlaps an earlier box of the segment
            if not bool(hit.any()):
                break
            a += int(hit.nonzero()[0, 0])
            cuts.append(a)
    return cuts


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


def _palette_lut(palette: np.ndarray, bits: int = LUT_BITS) -> np.ndarray:
    """Nearest palette index of every colour quantised to ``bits`` bits per channel."""
    levels = 1 << bits
    centres = (torch.arange(levels, dtype=torch.float32) + 0.5) * (256 / levels)
    grid = torch.stack(torch.meshgrid(centres, centres, centres, indexing="ij"), -1).reshape(-1, 3)
    pal = torch.from_numpy(palette).float()
    index = torch.cdist(grid, pal).argmin(1).to(torch.uint8)
    return index.numpy()  # flat: index (r >> s) * levels^2 + (g >> s) * levels + (b >> s)


def _indexed(frame: np.ndarray, lut: np.ndarray, palette: np.ndarray):
    from PIL import Image

    shift = 8 - LUT_BITS
    q = (frame >> shift).astype(np.intp)
    key = (q[..., 0] << (2 * LUT_BITS)) | (q[..., 1] << LUT_BITS) | q[..., 2]
    image = Image.fromarray(lut[key], "P")
    image.putpalette(palette.reshape(-1).tolist())
    return image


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
