"""MyPaint as a painting medium: a small ctypes binding to libmypaint-1.5 and :class:`MyPaintMedium`.

The binding covers only what painting strokes needs: a fixed-size tiled surface, brushes loaded from
the ``.myb`` files of Debian's ``mypaint-brushes`` (chosen by name, e.g. ``"classic/brush"``), the
brush colour and radius, ``stroke_to`` events, and reading the tiles back.

:class:`MyPaintMedium` implements the painter's canvas-backend interface (``draw``, ``read``,
``image``), so the canvas a policy observes can be the one MyPaint painted (closed loop).

Pixels: the surface holds 64 x 64 tiles of 16-bit premultiplied RGBA in MyPaint's fixed-point
scale (1.0 = 2**15). The canvas starts transparent (as a fresh MyPaint layer) and is read as if
over white paper. Coordinates follow :mod:`paint_rl.render.raster`: ``(row, col)`` with pixel ``(i, j)``
centred at ``(i, j)``, which is MyPaint's point ``(x, y) = (j + 0.5, i + 0.5)``.

Requires the Debian packages ``libmypaint-1.5-1`` and ``mypaint-brushes``; without them,
:func:`load_library` (and everything built on it) raises :class:`MyPaintUnavailable` naming them.
"""

from __future__ import annotations

import colorsys
import ctypes
import ctypes.util
import difflib
import logging
import math
import os
from functools import cache
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

log = logging.getLogger(__name__)

__all__ = [
    "APT_PACKAGES",
    "DEFAULT_BRUSH",
    "MyPaintBrush",
    "MyPaintMedium",
    "MyPaintSurface",
    "MyPaintUnavailable",
    "brush_dirs",
    "find_brush",
    "list_brushes",
    "load_library",
]

#: Debian packages providing the library and the brush files.
APT_PACKAGES = "libmypaint-1.5-1 mypaint-brushes"
#: The brush used when none is named: David Revoy's opaque paint brush (its width follows the radius).
DEFAULT_BRUSH = "deevad/brush"
#: Fixed-point one of MyPaint's 16-bit pixels.
_FIX15_ONE = 1 << 15
_LIBRARY_NAMES = ("libmypaint-1.5.so.1", "libmypaint.so")
_BRUSH_ROOTS = ("/usr/share/mypaint-data/1.0/brushes", "/usr/share/mypaint-data/2.0/brushes")


class MyPaintUnavailable(ImportError):
    """libmypaint or the MyPaint brushes are not installed."""


# ---------------------------------------------------------------------------------------- the library
class _Rectangle(ctypes.Structure):
    _fields_ = [("x", ctypes.c_int), ("y", ctypes.c_int), ("width", ctypes.c_int), ("height", ctypes.c_int)]


class _TileRequest(ctypes.Structure):
    _fields_ = [
        ("tx", ctypes.c_int),
        ("ty", ctypes.c_int),
        ("readonly", ctypes.c_int),
        ("buffer", ctypes.POINTER(ctypes.c_uint16)),
        ("context", ctypes.c_void_p),
        ("thread_id", ctypes.c_int),
        ("mipmap_level", ctypes.c_int),
    ]


def _declare(lib: ctypes.CDLL) -> None:
    """Argument and result types of the functions used (C signatures from libmypaint's headers)."""
    p, i, f, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_float, ctypes.c_double
    signatures = {
        "mypaint_fixed_tiled_surface_new": ([i, i], p),
        "mypaint_fixed_tiled_surface_interface": ([p], p),
        "mypaint_surface_begin_atomic": ([p], None),
        "mypaint_surface_end_atomic": ([p, ctypes.POINTER(_Rectangle)], None),
        "mypaint_surface_unref": ([p], None),
        "mypaint_tile_request_init": ([ctypes.POINTER(_TileRequest), i, i, i, i], None),
        "mypaint_tiled_surface_tile_request_start": ([p, ctypes.POINTER(_TileRequest)], None),
        "mypaint_tiled_surface_tile_request_end": ([p, ctypes.POINTER(_TileRequest)], None),
        "mypaint_brush_new": ([], p),
        "mypaint_brush_unref": ([p], None),
        "mypaint_brush_from_defaults": ([p], None),
        "mypaint_brush_from_string": ([p, ctypes.c_char_p], i),
        "mypaint_brush_reset": ([p], None),
        "mypaint_brush_new_stroke": ([p], None),
        "mypaint_brush_stroke_to": ([p, p, f, f, f, f, f, d], i),
        "mypaint_brush_set_base_value": ([p, i, f], None),
        "mypaint_brush_get_base_value": ([p, i], f),
        "mypaint_brush_setting_from_cname": ([ctypes.c_char_p], i),
    }
    for name, (args, res) in signatures.items():
        fn = getattr(lib, name)
        fn.argtypes = args
        fn.restype = res


@cache
def load_library() -> ctypes.CDLL:
    """The loaded libmypaint, with argument types declared.

    Raises:
        MyPaintUnavailable: the library is missing; the message names the apt packages.
    """
    names = list(_LIBRARY_NAMES)
    found = ctypes.util.find_library("mypaint-1.5")
    if found:
        names.insert(0, found)
    errors = []
    for name in names:
        try:
            lib = ctypes.CDLL(name)
        except OSError as exc:
            errors.append(str(exc))
            continue
        try:
            _declare(lib)
        except AttributeError as exc:  # some other libmypaint (0.x / 2.x) with a different API
            errors.append(f"{name}: {exc}")
            continue
        return lib
    raise MyPaintUnavailable(
        "libmypaint-1.5 is not installed (needed for the MyPaint medium); on Debian/Ubuntu run "
        f"`apt-get install {APT_PACKAGES}`. Tried: " + "; ".join(errors)
    )


@cache
def _setting(cname: str) -> int:
    value = load_library().mypaint_brush_setting_from_cname(cname.encode())
    if value < 0:
        raise ValueError(f"libmypaint has no brush setting {cname!r}")
    return value


# ------------------------------------------------------------------------------------------ brushes
def brush_dirs() -> list[Path]:
    """Folders searched for ``.myb`` files: ``$PAINT_RL_MYPAINT_BRUSHES`` (``os.pathsep``-separated) first."""
    extra = os.environ.get("PAINT_RL_MYPAINT_BRUSHES", "")
    roots = [Path(p) for p in extra.split(os.pathsep) if p] + [Path(p) for p in _BRUSH_ROOTS]
    return [r for r in roots if r.is_dir()]


def list_brushes() -> list[str]:
    """Names (``"group/name"``) of the installed MyPaint brushes, sorted."""
    names = set()
    for root in brush_dirs():
        names.update(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.myb"))
    return sorted(names)


def find_brush(name: str) -> Path:
    """The ``.myb`` file of a brush named ``"group/name"``, or ``"name"`` when that is unambiguous.

    Raises:
        MyPaintUnavailable: no brush folder exists (``mypaint-brushes`` is not installed).
        ValueError: unknown or ambiguous name; the message lists close matches.
    """
    roots = brush_dirs()
    if not roots:
        raise MyPaintUnavailable(
            f"no MyPaint brush folder found (looked in {', '.join(_BRUSH_ROOTS)}); on Debian/Ubuntu run "
            f"`apt-get install {APT_PACKAGES}`"
        )
    name = name.removesuffix(".myb")
    for root in roots:
        path = root / f"{name}.myb"
        if path.is_file():
            return path
    names = list_brushes()
    bare = [n for n in names if n.rsplit("/", 1)[-1] == name]
    if len(bare) == 1:
        return find_brush(bare[0])
    if len(bare) > 1:
        raise ValueError(f"MyPaint brush name {name!r} is ambiguous: {bare}")
    close = difflib.get_close_matches(name, names, n=5, cutoff=0.4)
    close += [n for n in difflib.get_close_matches(name, [n.rsplit("/", 1)[-1] for n in names], n=3) if n]
    hint = f"close matches: {sorted(set(close))}" if close else f"{len(names)} brushes installed"
    raise ValueError(
        f"unknown MyPaint brush {name!r} ({hint}; see paint_rl.render.mypaint.list_brushes() for all names)"
    )


class MyPaintBrush:
    """A libmypaint brush loaded from a ``.myb`` file (or MyPaint's built-in defaults).

    Args:
        name: brush name (see :func:`list_brushes`) or a path to a ``.myb`` file.
    """

    def __init__(self, name: str | os.PathLike = DEFAULT_BRUSH):
        self._lib = load_library()
        self._ptr = self._lib.mypaint_brush_new()
        if not self._ptr:
            raise MemoryError("mypaint_brush_new failed")
        self.name = str(name)
        path = Path(name)
        if path.suffix != ".myb" or not path.is_file():
            path = find_brush(self.name)
        text = path.read_text(encoding="utf-8")
        if not self._lib.mypaint_brush_from_string(self._ptr, text.encode("utf-8")):
            raise ValueError(f"libmypaint could not parse the brush file {path}")
        self._radius = self.get("radius_logarithmic")
        self._opaque = self.get("opaque")

    def set(self, setting: str, value: float) -> None:
        """Set a setting's base value by its canonical name (``"color_h"``, ``"opaque"``...)."""
        self._lib.mypaint_brush_set_base_value(self._ptr, _setting(setting), float(value))

    def get(self, setting: str) -> float:
        """A setting's base value."""
        return float(self._lib.mypaint_brush_get_base_value(self._ptr, _setting(setting)))

    def set_color(self, rgb) -> None:
        """Brush colour from RGB in [0, 1] (MyPaint stores it as HSV)."""
        h, s, v = colorsys.rgb_to_hsv(*(min(max(float(c), 0.0), 1.0) for c in rgb))
        self.set("color_h", h)
        self.set("color_s", s)
        self.set("color_v", v)

    def set_diameter(self, width: float, scale_opacity: float = 1.0) -> None:
        """Base radius from a stroke diameter in pixels; the file's opacity times ``scale_opacity``."""
        self.set("radius_logarithmic", math.log(max(float(width), 0.2) / 2.0))
        self.set("opaque", self._opaque * float(scale_opacity))

    def __del__(self):
        ptr, self._ptr = getattr(self, "_ptr", None), None
        if ptr:
            self._lib.mypaint_brush_unref(ptr)

    def __repr__(self) -> str:
        return f"MyPaintBrush({self.name!r})"


# ------------------------------------------------------------------------------------------ surface
class MyPaintSurface:
    """A fixed-size libmypaint tiled surface whose pixels are readable as a numpy array.

    ``tiles`` is a writable ``(tiles_h, tiles_w, T, T, 4)`` uint16 view of the library's own
    buffer (no copy), premultiplied RGBA with 1.0 = 2**15.
    """

    def __init__(self, height: int, width: int):
        if height < 1 or width < 1:
            raise ValueError(f"surface size must be positive, got {height} x {width}")
        self._lib = lib = load_library()
        self.height, self.width = int(height), int(width)
        self._fixed = lib.mypaint_fixed_tiled_surface_new(self.width, self.height)
        if not self._fixed:
            raise MemoryError(f"mypaint_fixed_tiled_surface_new({width}, {height}) failed")
        self.ptr = lib.mypaint_fixed_tiled_surface_interface(self._fixed)
        self.tiles = self._map_tiles()
        self.clear()

    def _tile_address(self, tx: int, ty: int) -> tuple[int, int]:
        req = _TileRequest()
        self._lib.mypaint_tile_request_init(ctypes.byref(req), 0, tx, ty, 1)
        self._lib.mypaint_tiled_surface_tile_request_start(self.ptr, ctypes.byref(req))
        address = ctypes.cast(req.buffer, ctypes.c_void_p).value or 0
        self._lib.mypaint_tiled_surface_tile_request_end(self.ptr, ctypes.byref(req))
        return address, ctypes.cast(self.ptr, ctypes.POINTER(_TiledSurfaceHead)).contents.tile_size

    def _map_tiles(self) -> np.ndarray:
        """View the surface's tile buffer, checking that tiles lie row-major in one block."""
        base, t = self._tile_address(0, 0)
        if not base or t <= 0:
            raise RuntimeError("libmypaint returned no tile buffer for tile (0, 0)")
        th, tw = -(-self.height // t), -(-self.width // t)
        tile_bytes = t * t * 4 * 2
        # The fixed surface allocates its tiles as one row-major array; check rather than assume.
        for tx, ty in {(tw - 1, 0), (0, th - 1), (tw - 1, th - 1)}:
            address, _ = self._tile_address(tx, ty)
            if address != base + (ty * tw + tx) * tile_bytes:
                raise RuntimeError("unexpected tile layout in libmypaint's fixed tiled surface")
        buf = (ctypes.c_uint16 * (th * tw * t * t * 4)).from_address(base)
        return np.ctypeslib.as_array(buf).reshape(th, tw, t, t, 4)

    @property
    def tile_size(self) -> int:
        return self.tiles.shape[2]

    def clear(self) -> None:
        """Make every pixel transparent (white paper on read)."""
        self.tiles[...] = 0

    def begin_atomic(self) -> None:
        self._lib.mypaint_surface_begin_atomic(self.ptr)

    def end_atomic(self) -> tuple[int, int, int, int]:
        """Flush the queued dabs; returns the touched box ``(r0, c0, r1, c1)`` (empty when none)."""
        roi = _Rectangle()
        self._lib.mypaint_surface_end_atomic(self.ptr, ctypes.byref(roi))
        if roi.width <= 0 or roi.height <= 0:
            return (0, 0, 0, 0)
        return (roi.y, roi.x, roi.y + roi.height, roi.x + roi.width)

    def rgba(self, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        """Raw ``(h, w, 4)`` uint16 premultiplied RGBA of a region, copying only the tiles it overlaps."""
        t = self.tile_size
        ty0, tx0 = r0 // t, c0 // t
        ty1, tx1 = -(-r1 // t), -(-c1 // t)
        block = self.tiles[ty0:ty1, tx0:tx1]  # (nty, ntx, t, t, 4)
        block = block.transpose(0, 2, 1, 3, 4).reshape((ty1 - ty0) * t, (tx1 - tx0) * t, 4)
        return block[r0 - ty0 * t : r1 - ty0 * t, c0 - tx0 * t : c1 - tx0 * t]

    def __del__(self):
        ptr, self.ptr = getattr(self, "ptr", None), None
        if ptr:
            self.tiles = None
            self._lib.mypaint_surface_unref(ptr)


class _TiledSurfaceHead(ctypes.Structure):
    """The public head of ``struct MyPaintTiledSurface`` up to ``tile_size`` (mypaint-tiled-surface.h)."""

    _fields_ = [
        ("parent", ctypes.c_void_p * 6),  # MyPaintSurface: six function pointers ...
        ("refcount", ctypes.c_int),  # ... and the reference count
        ("tile_request_start", ctypes.c_void_p),
        ("tile_request_end", ctypes.c_void_p),
        ("surface_do_symmetry", ctypes.c_int),
        ("surface_center_x", ctypes.c_float),
        ("operation_queue", ctypes.c_void_p),
        ("dirty_bbox", _Rectangle),
        ("threadsafe_tile_requests", ctypes.c_int),
        ("tile_size", ctypes.c_int),
    ]


# ------------------------------------------------------------------------------------------- medium
class MyPaintMedium:
    """A MyPaint canvas behind the painter's medium interface (``draw``, ``read``, ``image``).

    Each stroke is one MyPaint stroke: the brush is reset (so a stroke does not depend on the
    previous one's dynamics), put down at ``p0`` and moved to ``p1`` in ``stroke_to`` events about
    every ``step`` pixels at a steady ``speed``, with constant ``pressure``. A stroke shorter than
    half its radius (a dab) rubs back and forth by a quarter radius, since MyPaint lays its dabs as
    the brush travels. The brush's base radius
    is set from the stroke width and its opacity scaled by the stroke's alpha; everything else
    (jitter, texture, smudging, pressure response) is the ``.myb`` brush's own behaviour.

    Brushes map pressure to radius very differently, so with ``calibrate=True`` the medium paints
    one test stroke on a scratch surface and scales all radii so that a stroke's painted width
    (the summed opacity across it over its peak opacity) matches the requested diameter; the
    factor is ``radius_scale``. Opacity is left to the brush.

    Args:
        height, width: canvas size in pixels.
        brush: MyPaint brush name (:func:`list_brushes`), ``.myb`` path, or a :class:`MyPaintBrush`.
        pressure: stylus pressure of every event, in [0, 1].
        speed: brush speed in pixels per second (MyPaint brushes react to speed).
        step: largest distance between two events, in pixels.
        calibrate: match painted widths to requested diameters (see above); else ``radius_scale = 1``.
        margin_width: the widest stroke expected; ``margin`` (int) is how many pixels beyond the
            round brush's footprint (``width / 2 + 0.5``) a stroke that wide may paint, for callers
            that pad windows (the painter reads ``medium.margin``). ``stroke_margin(width)`` gives
            the reach of any width.
    """

    #: Diameter of the calibration stroke, in pixels.
    CALIBRATION_WIDTH = 16.0

    def __init__(
        self,
        height: int,
        width: int,
        *,
        brush: str | os.PathLike | MyPaintBrush = DEFAULT_BRUSH,
        pressure: float = 0.5,
        speed: float = 400.0,
        step: float = 4.0,
        calibrate: bool = True,
        margin_width: float = 48.0,
    ):
        if not 0.0 <= pressure <= 1.0:
            raise ValueError(f"pressure must lie in [0, 1], got {pressure}")
        if speed <= 0 or step <= 0:
            raise ValueError(f"speed and step must be positive, got {speed}, {step}")
        self.surface = MyPaintSurface(height, width)
        self.brush = brush if isinstance(brush, MyPaintBrush) else MyPaintBrush(brush)
        self.height, self.width = self.surface.height, self.surface.width
        self.pressure, self.speed, self.step = float(pressure), float(speed), float(step)
        self._lib = load_library()
        self.radius_scale = 1.0
        if calibrate:
            self.radius_scale = self._calibrate()
        self.reach = self._measure_reach()
        self.margin = math.ceil(self.stroke_margin(margin_width) - margin_width / 2 - 0.5)

    def stroke_margin(self, width: float) -> float:
        """How far from its segment a stroke of diameter ``width`` may paint (like ``Brush.margin``).

        An estimate from one test stroke (``reach``, the farthest painted pixel over the requested
        radius), with a quarter more for the brush's random jitter, plus the anti-aliasing pixel.
        """
        return (1.0 + 1.25 * max(self.reach - 1.0, 0.0)) * width / 2 + 1.5

    def _test_stroke(self, w: float) -> np.ndarray:
        """Alpha ``(6w, 12w)`` of one black stroke of diameter ``w`` along row ``3w``, columns ``2w..10w``."""
        scratch, self.surface = self.surface, MyPaintSurface(int(6 * w), int(12 * w))
        try:
            self.draw([[3 * w, 2 * w]], [[3 * w, 10 * w]], [w], [[0.0, 0.0, 0.0]])
            return self.surface.rgba(0, 0, int(6 * w), int(12 * w))[..., 3].astype(np.float64) / _FIX15_ONE
        finally:
            self.surface = scratch

    def _measure_reach(self) -> float:
        w = self.CALIBRATION_WIDTH
        rows, cols = np.nonzero(self._test_stroke(w) > 1.0 / 255)
        if rows.size == 0:
            return 1.0
        dc = np.clip(cols, 2 * w, 10 * w) - cols
        distance = np.hypot(rows - 3 * w, dc)
        return float(distance.max() / (w / 2))

    def _calibrate(self) -> float:
        w = self.CALIBRATION_WIDTH
        a = self._test_stroke(w)[:, int(4 * w) : int(8 * w)]
        peak = a.max(axis=0)
        painted = peak > 0.02
        if not painted.any():
            log.warning("MyPaint brush %s painted nothing in calibration; radius_scale = 1", self.brush.name)
            return 1.0
        measured = float((a.sum(axis=0)[painted] / peak[painted]).mean())
        scale = float(np.clip(w / max(measured, 1e-3), 0.05, 20.0))
        log.debug(
            "MyPaint brush %s: calibration width %.1f px -> scale %.3f", self.brush.name, measured, scale
        )
        return scale

    @property
    def shape(self) -> tuple[int, int, int]:
        return (3, self.height, self.width)

    def clear(self) -> None:
        """Back to a blank (white) canvas."""
        self.surface.clear()

    def draw(self, p0: Tensor, p1: Tensor, width: Tensor, color: Tensor, alpha: Tensor | float = 1.0):
        """Paint an ordered batch of strokes.

        Args:
            p0, p1: ``(N, 2)`` endpoints in pixels, ``(row, col)``.
            width: ``(N,)`` diameters in pixels.
            color: ``(N, 3)`` RGB in [0, 1].
            alpha: scalar or ``(N,)`` opacity in [0, 1] (scales the brush's opacity).

        Returns:
            The touched box ``(r0, c0, r1, c1)`` as reported by libmypaint (empty when nothing painted).
        """
        p0 = torch.as_tensor(p0, dtype=torch.float64).reshape(-1, 2)
        n = p0.shape[0]
        p1 = torch.as_tensor(p1, dtype=torch.float64).reshape(n, 2)
        width = torch.as_tensor(width, dtype=torch.float64).reshape(n)
        color = torch.as_tensor(color, dtype=torch.float64).reshape(n, 3)
        alpha = torch.as_tensor(alpha, dtype=torch.float64).expand(n)
        for name, t in (("p0", p0), ("p1", p1), ("width", width), ("color", color), ("alpha", alpha)):
            if not torch.isfinite(t).all():
                raise ValueError(f"MyPaintMedium.draw: {name} holds NaN or infinite values")
        lib, brush = self._lib, self.brush._ptr
        self.surface.begin_atomic()
        for (r0, c0), (r1, c1), w, rgb, a in zip(
            p0.tolist(), p1.tolist(), width.tolist(), color.tolist(), alpha.clamp(0, 1).tolist(), strict=True
        ):
            self.brush.set_color(rgb)
            self.brush.set_diameter(w * self.radius_scale, a)
            lib.mypaint_brush_reset(brush)
            lib.mypaint_brush_new_stroke(brush)
            self._stroke(c0 + 0.5, r0 + 0.5, c1 + 0.5, r1 + 0.5, w * self.radius_scale / 2)
        return self.surface.end_atomic()

    def _stroke(self, x0: float, y0: float, x1: float, y1: float, radius: float) -> None:
        lib, brush, surf = self._lib, self.brush._ptr, self.surface.ptr
        # After a reset the first event only places the brush (no paint).
        lib.mypaint_brush_stroke_to(brush, surf, x0, y0, 0.0, 0.0, 0.0, 1.0)
        path = [(x0, y0), (x1, y1)]
        if math.hypot(x1 - x0, y1 - y0) < radius / 2:
            # MyPaint lays dabs as the brush travels, so a dot (or a very short stroke) would leave
            # almost nothing: rub back and forth by a quarter radius instead.
            q = radius / 4
            path = [(x0, y0), (x0 + q, y0), (x0 - q, y0), (x1, y1)]
        lib.mypaint_brush_stroke_to(brush, surf, x0, y0, self.pressure, 0.0, 0.0, 1e-3)
        for (xa, ya), (xb, yb) in zip(path, path[1:], strict=False):
            length = math.hypot(xb - xa, yb - ya)
            k = max(1, math.ceil(length / self.step))
            dt = max(length / k / self.speed, 1e-3)
            for j in range(1, k + 1):
                x, y = xa + (xb - xa) * j / k, ya + (yb - ya) * j / k
                lib.mypaint_brush_stroke_to(brush, surf, x, y, self.pressure, 0.0, 0.0, dt)
        lib.mypaint_brush_stroke_to(brush, surf, x1, y1, 0.0, 0.0, 0.0, 1e-3)

    def read(self, r0: int, c0: int, r1: int, c1: int) -> Tensor:
        """``(3, h, w)`` float32 RGB in [0, 1] of rows ``r0:r1``, columns ``c0:c1``, over white paper."""
        r0, r1 = max(int(r0), 0), min(int(r1), self.height)
        c0, c1 = max(int(c0), 0), min(int(c1), self.width)
        if r1 <= r0 or c1 <= c0:
            return torch.ones(3, max(r1 - r0, 0), max(c1 - c0, 0))
        raw = torch.from_numpy(self.surface.rgba(r0, c0, r1, c1).astype(np.float32))
        raw = raw.permute(2, 0, 1).div_(_FIX15_ONE)
        return (raw[:3] + (1.0 - raw[3:4])).clamp_(0.0, 1.0)

    def image(self) -> Tensor:
        """The whole canvas, ``(3, H, W)``."""
        return self.read(0, 0, self.height, self.width)

    @property
    def spec(self) -> str:
        """The :func:`paint_rl.render.media.make_medium` spec that rebuilds this medium."""
        return f"mypaint:{self.brush.name}"

    def __repr__(self) -> str:
        return f"MyPaintMedium({self.height}x{self.width}, brush={self.brush.name!r})"
