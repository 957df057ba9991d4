"""Reference images and the seeded patch sampler.

Sources of reference images:

* ``"builtin"``: the colour photographs bundled in scikit-image's wheel (no download);
* a folder of user images (``.jpg``, ``.jpeg``, ``.png``, ``.webp``, ``.bmp``, ``.tif``);
* a list of image files.

Every image is converted to 8-bit RGB: grayscale is replicated, alpha is composited over white,
16-bit and float images are rescaled; a file's EXIF orientation and colour profile are applied.
Images are read one at a time while patches are cut, so a :class:`PatchBank` holds only its
patches, never the whole dataset.
"""

from __future__ import annotations

import io
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

log = logging.getLogger(__name__)

__all__ = [
    "cut_patches",
    "redraw_same_image",
    "BUILTIN_HELDOUT",
    "IMAGE_SUFFIXES",
    "ImageError",
    "ImageSource",
    "PatchBank",
    "image_files",
    "load_image",
    "to_rgb8",
]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff")
BUILTIN_NAMES = (
    "astronaut",
    "coffee",
    "rocket",
    "hubble_deep_field",
    "immunohistochemistry",
    "retina",
    "chelsea",
    "stereo_motorcycle",
)
#: The built-in images kept out of training, for the benchmarks.
BUILTIN_HELDOUT = ("chelsea", "stereo_motorcycle")
#: Default limit on the pixels of one image (a guard against decompression bombs).
MAX_PIXELS = 64_000_000


class ImageError(ValueError):
    """An image that cannot be used: unreadable, corrupt, too large, too small, or no image at all."""


def to_rgb8(array: np.ndarray, name: str = "image") -> np.ndarray:
    """Convert an image array (gray, RGB, RGBA; uint8, uint16, bool or float) to ``(H, W, 3)`` uint8.

    uint8 is read as 0-255 and uint16 as 0-65535; floats on [0, 1] (or 0-255 when their maximum
    exceeds 1); other integer types as 8 bit when they fit, else 16 bit. Values outside the range
    are clipped. Grayscale is replicated into three channels and alpha is composited over white.
    A contiguous, writable ``(H, W, 3)`` uint8 array is returned as it is (not copied).

    Raises:
        ImageError: an unsupported shape, or NaN or infinite values.
    """
    a = np.asarray(array)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 2, 3, 4):
        raise ImageError(f"{name}: unsupported image shape {a.shape}")
    if a.dtype == np.uint8 and a.shape[2] == 3:  # already what is asked for (no float round trip)
        return np.require(a, requirements=["C", "W"])  # a copy only if read-only or strided
    if a.dtype == np.uint8:
        f = a.astype(np.float32) / 255.0
    elif a.dtype == bool:
        f = a.astype(np.float32)
    elif a.dtype.kind == "u" and a.dtype.itemsize == 2:
        # 16-bit files: scaled by their type, not their content (a dark 16-bit image stays dark).
        f = a.astype(np.float32) / 65535.0
    elif np.issubdtype(a.dtype, np.integer):
        # Wider integers (Pillow's 32-bit "I" mode) carry no bit depth: 8 bit if the values fit.
        top = 65535.0 if a.max(initial=0) > 255 else 255.0
        f = a.astype(np.float32) / top
    else:
        f = a.astype(np.float32)
        if f.max(initial=0.0) > 1.0:
            f = f / 255.0
    if not np.isfinite(f).all():
        raise ImageError(f"{name}: image holds NaN or infinite values")
    f = np.clip(f, 0.0, 1.0)
    channels = f.shape[2]
    if channels in (2, 4):  # composite the alpha channel over white
        alpha = f[:, :, -1:]
        f = f[:, :, :-1] * alpha + (1.0 - alpha)
    if f.shape[2] == 1:
        f = np.repeat(f, 3, axis=2)
    return np.round(f * 255.0).astype(np.uint8)


def as_displayed(img, name: str | Path = "image"):
    """A Pillow image as viewers show it: turned by its EXIF orientation tag (a phone's portrait
    photos are stored sideways with such a tag), and converted to sRGB from an embedded ICC colour
    profile other than sRGB (Display P3, Adobe RGB, a CMYK press profile), since the painter's
    pixels and its outputs are read as sRGB. A profile that cannot be read is ignored, with a
    warning: its values are taken as sRGB."""
    from PIL import ImageOps

    ImageOps.exif_transpose(img, in_place=True)  # no copy where there is nothing to turn
    icc = img.info.get("icc_profile")
    if not icc or img.mode not in ("RGB", "RGBA", "CMYK"):
        return img
    try:
        from PIL import ImageCms  # a Pillow built without Little CMS has none
    except ImportError:
        log.warning("%s: its colour profile is ignored (this Pillow has no ImageCms)", name)
        return img
    try:
        profile = ImageCms.ImageCmsProfile(io.BytesIO(icc))
        if "srgb" in ImageCms.getProfileDescription(profile).lower():
            return img  # already what the pixels are read as: no round trip
        mode = "RGBA" if img.mode == "RGBA" else "RGB"
        return ImageCms.profileToProfile(img, profile, ImageCms.createProfile("sRGB"), outputMode=mode)
    except (ImageCms.PyCMSError, OSError, ValueError) as exc:
        log.warning("%s: its colour profile cannot be used (%s); its values are taken as sRGB", name, exc)
        return img


def load_image(path: str | Path, max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """Read an image file as ``(H, W, 3)`` uint8 RGB, as viewers show it (:func:`as_displayed`).

    Raises:
        ImageError: the file is missing, not an image, corrupt, or has more than ``max_pixels``
            pixels. The message names the file.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if path.is_dir():
        raise ImageError(f"{path}: is a folder, not an image file")
    if not path.is_file():
        raise ImageError(f"{path}: no such file")
    limit = Image.MAX_IMAGE_PIXELS  # our max_pixels replaces Pillow's own bomb limit
    try:
        Image.MAX_IMAGE_PIXELS = None
        with Image.open(path) as img:
            w, h = img.size
            if w * h > max_pixels:
                raise ImageError(
                    f"{path}: {w} x {h} = {w * h} pixels exceeds the limit of {max_pixels} "
                    "(raise max_pixels to allow it)"
                )
            img.load()
            img = as_displayed(img, path)
            mode = img.mode
            if mode in ("P", "PA", "CMYK", "YCbCr", "LAB", "HSV", "1"):
                img = img.convert("RGBA" if "transparency" in img.info or mode == "PA" else "RGB")
            elif mode == "LA":
                img = img.convert("RGBA")
            array = np.asarray(img)
    except ImageError:
        raise
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise ImageError(f"{path}: cannot read image ({exc})") from exc
    except Image.DecompressionBombError as exc:  # pragma: no cover - caught above by max_pixels
        raise ImageError(f"{path}: {exc}") from exc
    finally:
        Image.MAX_IMAGE_PIXELS = limit
    return to_rgb8(array, str(path))


def image_files(folder: str | Path) -> list[Path]:
    """The image files (by suffix, :data:`IMAGE_SUFFIXES`, any case) in ``folder``, not in its
    subfolders, sorted by name; raises :class:`ImageError` for a missing folder or one without any."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ImageError(f"{folder}: not a folder")
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not paths:
        raise ImageError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    return paths


def _builtin_loader(name: str) -> Callable[[], np.ndarray]:
    def load() -> np.ndarray:
        import skimage.data

        image = getattr(skimage.data, name)()
        if isinstance(image, tuple):  # stereo_motorcycle gives (left, right, disparity)
            image = image[0]
        return to_rgb8(image, name)

    return load


@dataclass(frozen=True)
class ImageSource:
    """An ordered collection of named, lazily loaded reference images."""

    names: tuple[str, ...]
    loaders: tuple[Callable[[], np.ndarray], ...]

    def __len__(self) -> int:
        return len(self.names)

    def load(self, i: int) -> np.ndarray:
        """The ``i``-th image as ``(H, W, 3)`` uint8."""
        return self.loaders[i]()

    @classmethod
    def builtin(cls, names: Sequence[str] = BUILTIN_NAMES) -> ImageSource:
        """scikit-image's bundled colour photographs."""
        unknown = set(names) - set(BUILTIN_NAMES)
        if unknown:
            raise ValueError(f"unknown built-in images {sorted(unknown)}; known: {BUILTIN_NAMES}")
        return cls(tuple(names), tuple(_builtin_loader(n) for n in names))

    @classmethod
    def files(cls, paths: Sequence[str | Path], max_pixels: int = MAX_PIXELS) -> ImageSource:
        """Image files, loaded when used."""
        paths = [Path(p) for p in paths]
        for p in paths:
            if not p.is_file():
                raise ImageError(f"{p}: no such file")
        return cls(
            tuple(str(p) for p in paths),
            tuple((lambda p=p: load_image(p, max_pixels)) for p in paths),
        )

    @classmethod
    def folder(cls, folder: str | Path, max_pixels: int = MAX_PIXELS) -> ImageSource:
        """Every image file (by suffix) in ``folder``, sorted by name (:func:`image_files`)."""
        return cls.files(image_files(folder), max_pixels)

    @classmethod
    def from_spec(cls, spec: str | Path | Sequence[str]) -> ImageSource:
        """``"builtin"``, a folder, an image file, or a list of files."""
        if isinstance(spec, (list, tuple)):
            return cls.files(spec)
        if str(spec) == "builtin":
            return cls.builtin()
        p = Path(spec)
        return cls.folder(p) if p.is_dir() else cls.files([p])

    @classmethod
    def training(cls, spec: str | Path | Sequence[str]) -> ImageSource:
        """The images an env with ``references=spec`` trains on: the built-in training split
        (without :data:`BUILTIN_HELDOUT`) for ``"builtin"``, else :meth:`from_spec`."""
        return cls.builtin().split()[0] if str(spec) == "builtin" else cls.from_spec(spec)

    def subset(self, indices: Sequence[int]) -> ImageSource:
        return ImageSource(tuple(self.names[i] for i in indices), tuple(self.loaders[i] for i in indices))

    def split(self, holdout: float | Sequence[str] = 0.2, seed: int = 0) -> tuple[ImageSource, ImageSource]:
        """``(train, heldout)``: held-out images by name, or a seeded fraction (at least one each).

        The built-in source splits on :data:`BUILTIN_HELDOUT` when ``holdout`` is left at its default
        and the source is exactly the built-in set.
        """
        if isinstance(holdout, (list, tuple)):
            missing = set(holdout) - set(self.names)
            if missing:
                raise ValueError(f"held-out images not in the source: {sorted(missing)}")
            held = [i for i, n in enumerate(self.names) if n in holdout]
        elif self.names == BUILTIN_NAMES and holdout == 0.2:
            held = [i for i, n in enumerate(self.names) if n in BUILTIN_HELDOUT]
        else:
            if len(self) < 2:
                raise ValueError("a split needs at least two images")
            k = min(max(1, round(holdout * len(self))), len(self) - 1)
            perm = torch.randperm(len(self), generator=torch.Generator().manual_seed(seed))
            held = sorted(perm[:k].tolist())
        train = [i for i in range(len(self)) if i not in held]
        return self.subset(train), self.subset(held)


def patch_std(patches: np.ndarray) -> np.ndarray:
    """Mean over channels of the per-channel standard deviation of ``(..., S, S, 3)`` uint8 patches, on [0, 1]."""
    flat = patches.reshape(*patches.shape[:-3], -1, 3).astype(np.float32)
    return flat.std(axis=-2).mean(axis=-1) / 255.0


def cut_patches(
    image: np.ndarray,
    want: int,
    patch_size: int,
    rng: np.random.Generator,
    min_std: float = 0.0,
    max_tries: int = 1,
) -> list[np.ndarray]:
    """Up to ``want`` uniformly placed ``patch_size`` crops of ``image`` (``(H, W, 3)``), in at most
    ``want * max_tries`` draws; crops whose :func:`patch_std` is under ``min_std`` are rejected."""
    h, w, _ = image.shape
    kept: list[np.ndarray] = []
    for _ in range(want * max_tries):
        if len(kept) == want:
            break
        r = int(rng.integers(0, h - patch_size + 1))
        c = int(rng.integers(0, w - patch_size + 1))
        patch = image[r : r + patch_size, c : c + patch_size]
        if patch_std(patch) >= min_std:
            kept.append(patch)
    return kept


def redraw_same_image(
    pick: Tensor, pool_ids: Tensor, target_ids: Tensor, draw, rounds: int, *, stop_early: bool = False
) -> Tensor:
    """Redraw the picks whose patch comes from the target's own image, ``rounds`` times at most.

    ``pick`` indexes a pool whose image ids are ``pool_ids``; ``draw()`` returns fresh picks of
    ``pick``'s shape. ``stop_early`` ends as soon as no pick shares its target's image (a device
    sync per round); without it the number of rounds is fixed, for code that must not sync.
    """
    for _ in range(rounds):
        same = pool_ids[pick] == target_ids
        if stop_early and not bool(same.any()):
            break
        pick = torch.where(same, draw(), pick)
    return pick


@dataclass
class PatchBank:
    """A fixed set of reference patches, ``(N, 3, S, S)`` uint8, with the image each came from.

    Built once by cutting seeded random patches from each image in turn (near-uniform patches,
    whose mean channel standard deviation is under ``min_std``, are rejected); sampled from with a
    ``torch.Generator``.
    """

    patches: Tensor
    image_ids: Tensor
    names: tuple[str, ...]

    @property
    def patch_size(self) -> int:
        return int(self.patches.shape[-1])

    def __len__(self) -> int:
        return int(self.patches.shape[0])

    @classmethod
    def build(
        cls,
        source: ImageSource,
        n: int = 4096,
        *,
        patch_size: int = 41,
        seed: int = 0,
        min_std: float = 0.04,
        max_tries: int = 50,
    ) -> PatchBank:
        """Cut ``n`` patches from ``source``, spread evenly over its images.

        Behaviour on bad images: an image smaller than the patch is skipped with a warning naming
        it; an image that yields fewer non-uniform patches than its share (a near-blank image) gives
        what it has, with a warning, and the shortfall is cut from the images after it. Unreadable
        files raise :class:`ImageError` naming the file. If no image gives a patch at all,
        :class:`ImageError` lists the images.
        """
        if n < 1:
            raise ValueError(f"a patch bank needs n >= 1 patches, got {n}")
        if patch_size < 1:
            raise ValueError(f"patch_size must be >= 1, got {patch_size}")
        if len(source) == 0:
            raise ImageError("the image source is empty")
        rng = np.random.default_rng(seed)
        patches: list[np.ndarray] = []
        ids: list[int] = []
        for i in range(len(source)):
            want = -(-(n - len(patches)) // (len(source) - i))  # an even share of what is still missing
            if want <= 0:
                break
            image = source.load(i)
            h, w, _ = image.shape
            if h < patch_size or w < patch_size:
                log.warning(
                    "%s: %d x %d is smaller than the %d px patch; skipped", source.names[i], w, h, patch_size
                )
                continue
            got = cut_patches(image, want, patch_size, rng, min_std, max_tries)
            if len(got) < want:
                log.warning(
                    "%s: only %d of %d patches were not near-uniform (std >= %g)",
                    source.names[i],
                    len(got),
                    want,
                    min_std,
                )
            patches.extend(got)
            ids.extend([i] * len(got))
        if not patches:
            raise ImageError(
                f"no usable {patch_size} px patch: every image is smaller than the patch or near-uniform "
                f"({', '.join(source.names)})"
            )
        # The last images fell short: repeat random patches so that the bank holds n of them.
        while len(patches) < n:
            j = int(rng.integers(0, len(patches)))
            patches.append(patches[j])
            ids.append(ids[j])
        array = np.stack(patches).transpose(0, 3, 1, 2).copy()
        return cls(torch.from_numpy(array), torch.tensor(ids), source.names)

    def get(self, index: Tensor, device: torch.device | str | None = None) -> Tensor:
        """Patches ``index`` as float ``(len(index), 3, S, S)`` in [0, 1]."""
        return self.patches[index.cpu()].to(device=device, dtype=torch.float32) / 255.0
