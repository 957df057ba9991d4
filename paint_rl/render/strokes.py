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
from paint_rl.render.raster import draw_strokes

log = logging.getLogger(__name__)

__all__ = ["FORMAT", "StrokeList", "write_svg", "write_timelapse"]

FORMAT = "paint_rl.render.strokes"
VERSION = 1
#: per-stroke shape of each array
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
) -> Path:
    """A GIF time-lapse made by replaying the strokes on a small canvas.

    The canvas is at most ``max_side`` pixels on its long side and a frame is taken every
    ``ceil(N / frames)`` strokes; frames are quantised to a palette as they are taken, so memory
    is bounded by ``frames * max_side**2`` bytes whatever the image size and stroke count.
    ``colors`` is the palette size of each frame (fewer: a smaller file).
    """

    path = Path(path)
    n = len(strokes)
    scale = min(1.0, max_side / max(strokes.height, strokes.width_px))
    from paint_rl.render.media import make_medium

    spec = brush if brush is not None else strokes.brush
    size = (max(1, round(strokes.height * scale)), max(1, round(strokes.width_px * scale)))
    medium = make_medium(spec, *size) if isinstance(spec, str) else None
    canvas = torch.ones(3, *size)
    every = max(1, -(-n // max(1, frames)))
    images = [_to_palette(canvas, colors)]
    for start in range(0, n, every):
        if medium is None:
            strokes.render(canvas, scale=scale, brush=spec, start=start, stop=start + every)
        else:
            strokes.draw_on(medium, scale=scale, start=start, stop=start + every)
            canvas = medium.image()
        images.append(_to_palette(canvas, colors))
    images.extend([images[-1]] * max(0, final_hold))
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=duration_ms,
        loop=0,
        optimize=False,
    )
    return path


def _to_palette(canvas: Tensor, colors: int = 255):
    from PIL import Image

    array = canvas.clamp(0, 1).mul(255).round().byte().permute(1, 2, 0).cpu().numpy()
    return Image.fromarray(array, "RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
