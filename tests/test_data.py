"""Reference data: image loading and conversion, sources, the patch sampler, the split, bad files."""

from __future__ import annotations

import logging
import struct
import sys
import zlib

import numpy as np
import pytest
import torch
from PIL import Image

from paint_rl.envs.data import (
    BUILTIN_HELDOUT,
    BUILTIN_NAMES,
    ImageError,
    ImageSource,
    PatchBank,
    load_image,
    patch_std,
    to_rgb8,
)
from tests.conftest import synthetic_images


def write_png16(path, array) -> None:
    """A 16-bit PNG (gray, RGB or RGBA) written by hand: Pillow cannot write 16-bit colour."""
    a = np.asarray(array, dtype=">u2")
    h, w = a.shape[:2]
    channels = 1 if a.ndim == 2 else a.shape[2]
    raw = b"".join(b"\x00" + a[r].tobytes() for r in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, 16, {1: 0, 3: 2, 4: 6}[channels], 0, 0, 0)
    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )
    path.write_bytes(png)


def source_of(images, prefix="img") -> ImageSource:
    return ImageSource(
        tuple(f"{prefix}{i}" for i in range(len(images))), tuple((lambda a=a: a) for a in images)
    )


# ---------------------------------------------------------------------- conversion
def test_to_rgb8_conversions():
    gray = np.array([[0, 128, 255]], dtype=np.uint8)
    assert to_rgb8(gray).tolist() == [[[0, 0, 0], [128, 128, 128], [255, 255, 255]]]
    rgba = np.array([[[255, 0, 0, 0], [255, 0, 0, 255], [0, 0, 0, 128]]], dtype=np.uint8)
    # Alpha is composited over white.
    assert to_rgb8(rgba).tolist() == [[[255, 255, 255], [255, 0, 0], [127, 127, 127]]]
    u16 = np.array([[0, 65535, 257 * 10]], dtype=np.uint16)
    assert to_rgb8(u16)[0, :, 0].tolist() == [0, 255, 10]
    dark16 = np.array([[0, 200]], dtype=np.uint16)  # values under 256 in a 16-bit image stay dark
    assert to_rgb8(dark16)[0, :, 0].tolist() == [0, 1]
    assert to_rgb8(np.array([[True, False]]))[0, :, 0].tolist() == [255, 0]
    assert to_rgb8(np.array([[0.0, 0.5, 1.0]]))[0, :, 0].tolist() == [0, 128, 255]
    assert to_rgb8(np.array([[0.0, 127.0, 255.0]]))[0, :, 0].tolist() == [0, 127, 255]
    with pytest.raises(ImageError, match="NaN"):
        to_rgb8(np.array([[0.0, np.nan]]), "nanimage")
    with pytest.raises(ImageError, match="shape"):
        to_rgb8(np.zeros((2, 2, 5)), "fivechannels")


# ---------------------------------------------------------------------- files
@pytest.fixture()
def rgb():
    return synthetic_images(1, size=64, seed=3)[0]


def test_load_common_formats(tmp_path, rgb):
    for suffix in ("png", "jpg", "webp"):
        path = tmp_path / f"a.{suffix}"
        Image.fromarray(rgb).save(path, quality=95) if suffix != "png" else Image.fromarray(rgb).save(path)
        out = load_image(path)
        assert out.shape == (64, 64, 3) and out.dtype == np.uint8
        assert np.abs(out.astype(int) - rgb.astype(int)).mean() < 6  # lossy formats are close


def test_load_grayscale_rgba_palette(tmp_path, rgb):
    Image.fromarray(rgb).convert("L").save(tmp_path / "g.png")
    g = load_image(tmp_path / "g.png")
    assert g.shape == (64, 64, 3) and (g[..., 0] == g[..., 1]).all() and (g[..., 1] == g[..., 2]).all()
    rgba = np.dstack([rgb, np.zeros((64, 64), np.uint8)])  # fully transparent
    Image.fromarray(rgba).save(tmp_path / "t.png")
    assert (load_image(tmp_path / "t.png") == 255).all()
    Image.fromarray(rgb).convert("LA").save(tmp_path / "la.png")
    assert load_image(tmp_path / "la.png").shape == (64, 64, 3)
    Image.fromarray(rgb).convert("P").save(tmp_path / "p.png")
    assert load_image(tmp_path / "p.png").shape == (64, 64, 3)


def test_load_16_bit_files(tmp_path):
    ramp = np.linspace(0, 65535, 48 * 48).reshape(48, 48).astype(np.uint16)
    write_png16(tmp_path / "gray16.png", ramp)
    g = load_image(tmp_path / "gray16.png")
    np.testing.assert_allclose(g[..., 0], ramp / 257.0, atol=1.0)
    write_png16(tmp_path / "dark16.png", ramp // 1000)  # max 65: a nearly black image
    assert load_image(tmp_path / "dark16.png").max() <= 1
    colour = np.dstack([ramp, ramp[::-1], ramp.T])
    write_png16(tmp_path / "rgb16.png", colour)
    c = load_image(tmp_path / "rgb16.png")
    np.testing.assert_allclose(c, colour / 257.0, atol=1.0)
    write_png16(tmp_path / "rgba16.png", np.dstack([colour, np.full_like(ramp, 65535)]))
    np.testing.assert_allclose(load_image(tmp_path / "rgba16.png"), colour / 257.0, atol=1.0)


def _s15(v: float) -> bytes:
    return struct.pack(">i", round(v * 65536))


def _xyz(x: float, y: float, z: float) -> bytes:
    return b"XYZ " + bytes(4) + _s15(x) + _s15(y) + _s15(z)


#: sRGB's primaries as an ICC profile holds them (XYZ, adapted to D50)
SRGB_RED, SRGB_GREEN, SRGB_BLUE = (0.4361, 0.2225, 0.0139), (0.3851, 0.7169, 0.0971), (0.1431, 0.0606, 0.7141)


def matrix_profile(red, green, blue, name: bytes = b"test RGB") -> bytes:
    """An ICC v2 display profile written by hand: these primaries, gamma 2.2 (Pillow makes only sRGB)."""
    desc = b"desc" + bytes(4) + struct.pack(">I", len(name) + 1) + name + bytes(1 + 8 + 3 + 67)
    curve = b"curv" + bytes(4) + struct.pack(">IH", 1, round(2.2 * 256)) + bytes(2)
    tags = [(b"desc", desc), (b"wtpt", _xyz(0.9642, 1.0, 0.8249)), (b"rXYZ", _xyz(*red))]
    tags += [(b"gXYZ", _xyz(*green)), (b"bXYZ", _xyz(*blue)), (b"cprt", b"text" + bytes(4) + b"none\0")]
    tags += [(b"rTRC", curve), (b"gTRC", curve), (b"bTRC", curve)]
    start = 128 + 4 + 12 * len(tags)
    table = data = b""
    for sig, body in tags:
        body += bytes(-len(body) % 4)
        table += sig + struct.pack(">II", start + len(data), len(body))
        data += body
    header = struct.pack(">I", start + len(data)) + bytes(4) + bytes([2, 0x10, 0, 0]) + b"mntrRGB XYZ "
    header += bytes(12) + b"acsp" + bytes(28) + _xyz(0.9642, 1.0, 0.8249)[8:] + bytes(48)
    assert len(header) == 128
    return header + struct.pack(">I", len(tags)) + table + data


def test_the_exif_orientation_is_applied(tmp_path):
    """A phone's portrait photo is stored sideways with an orientation tag: painted as it is shown."""
    stored = np.zeros((40, 64, 3), np.uint8)
    stored[:5, :5] = 255  # a white corner, top left as stored
    stored[:, 32:, 0] = 200  # the right half red
    for suffix, tag, shown in [
        ("png", 6, np.rot90(stored, -1)),
        ("jpg", 8, np.rot90(stored)),
        ("png", 1, stored),
    ]:
        img = Image.fromarray(stored)
        exif = img.getexif()
        exif[0x0112] = tag  # 6: turn 90 degrees clockwise to show it; 8: anticlockwise; 1: as stored
        path = tmp_path / f"o{tag}.{suffix}"
        img.save(path, exif=exif, quality=95)
        out = load_image(path)
        assert out.shape == shown.shape
        assert np.abs(out.astype(int) - shown.astype(int)).mean() < 3


def test_an_embedded_colour_profile_is_converted_to_srgb(tmp_path, rgb, caplog, monkeypatch):
    pixels = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [128, 128, 128]]], np.uint8)

    def saved(name, **kw):
        Image.fromarray(pixels).save(tmp_path / name, **kw)
        return load_image(tmp_path / name)

    # a profile whose red is sRGB's green and the other way round: the colours a viewer shows
    swapped = saved("swapped.png", icc_profile=matrix_profile(SRGB_GREEN, SRGB_RED, SRGB_BLUE))
    assert (swapped[0, 0] == [0, 255, 0]).all() and (swapped[0, 1] == [255, 0, 0]).all()
    assert (swapped[0, 2] == [0, 0, 255]).all() and np.abs(swapped[0, 3].astype(int) - 128).max() <= 2
    # sRGB's primaries under another name: converted, about the same values
    same = saved("srgb_like.png", icc_profile=matrix_profile(SRGB_RED, SRGB_GREEN, SRGB_BLUE))
    assert np.abs(same.astype(int) - pixels).max() <= 2
    # an sRGB profile: the values as they are, no round trip
    from PIL import ImageCms

    srgb = ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB")).tobytes()
    assert (saved("srgb.png", icc_profile=srgb) == pixels).all()
    # transparency still composited over white, after the conversion
    rgba = np.dstack([pixels, np.array([[255, 255, 0, 255]], np.uint8)])
    Image.fromarray(rgba).save(
        tmp_path / "a.png", icc_profile=matrix_profile(SRGB_GREEN, SRGB_RED, SRGB_BLUE)
    )
    out = load_image(tmp_path / "a.png")
    assert (out[0, 0] == [0, 255, 0]).all() and (out[0, 2] == 255).all()
    # a profile that cannot be read: a warning naming the file, the values as they are
    with caplog.at_level(logging.WARNING, logger="paint_rl.envs.data"):
        assert (saved("broken.png", icc_profile=b"not a profile") == pixels).all()
    assert "broken.png" in caplog.text and "colour profile" in caplog.text
    # a Pillow without Little CMS: the profile ignored, with a warning, the values as they are
    import PIL

    monkeypatch.setitem(sys.modules, "PIL.ImageCms", None)
    monkeypatch.delattr(PIL, "ImageCms")
    with caplog.at_level(logging.WARNING, logger="paint_rl.envs.data"):
        assert (load_image(tmp_path / "swapped.png") == pixels).all()
    assert "has no ImageCms" in caplog.text


def test_unreadable_files_name_the_file(tmp_path, rgb):
    Image.fromarray(rgb).save(tmp_path / "full.png")
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "truncated.png").write_bytes(data[: len(data) // 2])
    (tmp_path / "text.jpg").write_text("not an image")
    (tmp_path / "empty.webp").write_bytes(b"")
    for name in ("truncated.png", "text.jpg", "empty.webp"):
        with pytest.raises(ImageError, match=name):
            load_image(tmp_path / name)
    with pytest.raises(ImageError, match="no such file"):
        load_image(tmp_path / "missing.png")
    with pytest.raises(ImageError, match="exceeds the limit"):
        load_image(tmp_path / "full.png", max_pixels=100)
    # A corrupt file in a folder fails when the bank reads it, naming it.
    folder = tmp_path / "mixed"
    folder.mkdir()
    Image.fromarray(rgb).save(folder / "a.png")
    (folder / "b.png").write_bytes(data[:100])
    with pytest.raises(ImageError, match="b.png"):
        PatchBank.build(ImageSource.folder(folder), 8)


def test_folder_source(tmp_path, rgb):
    with pytest.raises(ImageError, match="not a folder"):
        ImageSource.folder(tmp_path / "nope")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ImageError, match="no images"):
        ImageSource.folder(tmp_path)
    Image.fromarray(rgb).save(tmp_path / "b.png")
    Image.fromarray(rgb).save(tmp_path / "a.JPG")
    src = ImageSource.folder(tmp_path)
    assert [p.rsplit("/", 1)[-1] for p in src.names] == ["a.JPG", "b.png"]
    assert src.load(1).shape == (64, 64, 3)
    assert ImageSource.from_spec(tmp_path).names == src.names
    assert ImageSource.from_spec(tmp_path / "b.png").names == (str(tmp_path / "b.png"),)
    assert len(ImageSource.from_spec([tmp_path / "a.JPG", tmp_path / "b.png"])) == 2
    with pytest.raises(ImageError, match="no such file"):
        ImageSource.files([tmp_path / "missing.png"])


def test_builtin_source():
    src = ImageSource.builtin(["chelsea"])
    image = src.load(0)
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    assert ImageSource.builtin().names == BUILTIN_NAMES
    with pytest.raises(ValueError, match="unknown built-in"):
        ImageSource.builtin(["lena"])


# ---------------------------------------------------------------------- patch bank
def test_bank_is_seeded_and_rejects_uniform_patches():
    images = synthetic_images(3, size=96)
    images[1][:, :48] = 128  # a half-uniform image: its flat half must never be cut
    a = PatchBank.build(source_of(images), 200, patch_size=17, seed=5)
    b = PatchBank.build(source_of(images), 200, patch_size=17, seed=5)
    c = PatchBank.build(source_of(images), 200, patch_size=17, seed=6)
    assert a.patches.shape == (200, 3, 17, 17) and a.patches.dtype == torch.uint8
    assert a.patch_size == 17 and len(a) == 200
    assert torch.equal(a.patches, b.patches) and torch.equal(a.image_ids, b.image_ids)
    assert not torch.equal(a.patches, c.patches)
    stds = patch_std(a.patches.permute(0, 2, 3, 1).numpy())
    assert stds.min() >= 0.04
    assert a.image_ids.bincount().tolist() == [67, 67, 66]
    got = a.get(torch.tensor([0, 3]))
    assert got.dtype == torch.float32 and got.shape == (2, 3, 17, 17) and got.min() >= 0 and got.max() <= 1


def test_bank_default_patch_size_is_41(bank):
    assert bank.patch_size == 41


def test_near_blank_and_small_images(caplog):
    textured = synthetic_images(1, size=300)[0]
    blank = np.full((80, 80, 3), 200, np.uint8)
    tiny = synthetic_images(1, size=20)[0]
    with caplog.at_level(logging.WARNING, logger="paint_rl.envs.data"):
        bank = PatchBank.build(source_of([blank, tiny, textured], "ref"), 30, patch_size=41)
    log = caplog.text
    assert "ref0: only 0 of 10" in log  # the near-blank image, named
    assert "ref1: 20 x 20 is smaller than the 41 px patch; skipped" in log
    # The shortfall is cut from the usable image, not made of repeated patches (with this seed
    # the 30 random positions in the 300 x 300 image happen to be distinct).
    assert bank.image_ids.tolist() == [2] * 30
    assert len(torch.unique(bank.patches.flatten(1), dim=0)) == 30
    with pytest.raises(ImageError, match="no usable 41 px patch.*ref0, ref1"):
        PatchBank.build(source_of([blank, tiny], "ref"), 10)
    with pytest.raises(ImageError, match="empty"):
        PatchBank.build(source_of([]), 10)
    with pytest.raises(ValueError, match="n >= 1"):
        PatchBank.build(source_of([textured]), 0)


def test_bank_from_a_folder_of_mixed_files(tmp_path):
    images = synthetic_images(2, size=64)
    Image.fromarray(images[0]).convert("L").save(tmp_path / "gray.png")
    Image.fromarray(np.dstack([images[1], np.full((64, 64), 255, np.uint8)])).save(tmp_path / "rgba.png")
    write_png16(tmp_path / "deep.png", images[0].astype(np.uint16) * 257)
    bank = PatchBank.build(ImageSource.folder(tmp_path), 12, patch_size=41, seed=1)
    assert bank.patches.shape == (12, 3, 41, 41)
    assert sorted(set(bank.image_ids.tolist())) == [0, 1, 2]


# ---------------------------------------------------------------------- split
def test_split():
    train, held = ImageSource.builtin().split()
    assert held.names == BUILTIN_HELDOUT
    assert set(train.names) | set(held.names) == set(BUILTIN_NAMES)
    assert not set(train.names) & set(held.names)
    src = source_of(synthetic_images(5, size=48))
    t1, h1 = src.split(0.4, seed=3)
    t2, h2 = src.split(0.4, seed=3)
    assert t1.names == t2.names and h1.names == h2.names
    assert len(h1) == 2 and len(t1) == 3 and not set(t1.names) & set(h1.names)
    t, h = src.split(["img1"])
    assert h.names == ("img1",) and "img1" not in t.names
    t, h = src.split(0.0)  # at least one held out, at least one kept
    assert len(h) == 1 and len(t) == 4
    with pytest.raises(ValueError, match="not in the source"):
        src.split(["nope"])
    with pytest.raises(ValueError, match="two images"):
        source_of(synthetic_images(1)).split(0.5)
