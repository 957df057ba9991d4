"""The libmypaint binding and the MyPaint medium, including a short closed-loop painting.

Skipped, with a message naming the apt packages, where libmypaint or the brushes are missing; CI sets
``PAINT_RL_REQUIRE_MYPAINT=1`` (and installs the packages), which turns the skip into a failure.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from paint_rl.envs.sim import l2_loss
from paint_rl.painter.closed_loop import greedy_paint
from paint_rl.render import mypaint
from paint_rl.render.media import make_medium
from tests.conftest import synthetic_images


def _unavailable() -> str | None:
    try:
        mypaint.load_library()
        mypaint.find_brush(mypaint.DEFAULT_BRUSH)
    except mypaint.MyPaintUnavailable as exc:
        return str(exc)
    return None


REASON = _unavailable()
REQUIRED = os.environ.get("PAINT_RL_REQUIRE_MYPAINT", "") not in ("", "0")
needs_mypaint = pytest.mark.skipif(REASON is not None and not REQUIRED, reason=REASON or "")


def test_missing_library_names_the_apt_packages(monkeypatch):
    monkeypatch.setattr(mypaint, "_LIBRARY_NAMES", ("libmypaint-does-not-exist.so.9",))
    monkeypatch.setattr(mypaint.ctypes.util, "find_library", lambda name: None)
    mypaint.load_library.cache_clear()
    try:
        with pytest.raises(ImportError, match="apt-get install libmypaint-1.5-1 mypaint-brushes"):
            mypaint.load_library()
    finally:
        monkeypatch.undo()
        mypaint.load_library.cache_clear()


def test_missing_brushes_name_the_apt_packages(monkeypatch):
    monkeypatch.setattr(mypaint, "brush_dirs", lambda: [])
    with pytest.raises(mypaint.MyPaintUnavailable, match="mypaint-brushes"):
        mypaint.find_brush("classic/pen")


@needs_mypaint
def test_brushes_by_name():
    names = mypaint.list_brushes()
    assert mypaint.DEFAULT_BRUSH in names and "classic/pen" in names
    assert mypaint.find_brush("classic/pen").name == "pen.myb"
    assert mypaint.find_brush("charcoal-01").parent.name == "tanda"  # unique bare name
    with pytest.raises(ValueError, match=r"unknown MyPaint brush 'deevad/bursh'.*deevad/brush"):
        mypaint.find_brush("deevad/bursh")
    with pytest.raises(ValueError, match="ambiguous"):
        mypaint.find_brush("pen")  # classic/pen, deevad/pen


@needs_mypaint
def test_brush_settings_round_trip():
    brush = mypaint.MyPaintBrush("classic/pen")
    brush.set_color((1.0, 0.0, 0.0))
    assert brush.get("color_s") == pytest.approx(1.0) and brush.get("color_v") == pytest.approx(1.0)
    brush.set_diameter(10.0)
    assert brush.get("radius_logarithmic") == pytest.approx(np.log(5.0), abs=1e-6)


@needs_mypaint
def test_stroke_changes_the_expected_region():
    medium = make_medium("mypaint", 128, 160)
    box = medium.draw(
        torch.tensor([[64.0, 30.0]]), torch.tensor([[64.0, 130.0]]), torch.tensor([12.0]), torch.zeros(1, 3)
    )
    image = medium.image()
    assert image.shape == (3, 128, 160) and image.dtype == torch.float32
    assert image.min() >= 0.0 and image.max() <= 1.0
    changed = (image < 0.999).any(0)
    rows, cols = changed.nonzero(as_tuple=True)
    # The painted stroke: a 12-px band around row 64 from column 30 to 130 (radius calibrated).
    assert rows.min() >= 64 - 12 and rows.max() <= 64 + 12
    assert cols.min() >= 30 - 12 and cols.max() <= 130 + 12
    assert image[:, 62:67, 40:120].max() < 0.05, "the stroke's core should be black"
    assert changed[64, 30:131].all()
    # The box libmypaint reports holds every changed pixel.
    r0, c0, r1, c1 = box
    assert r0 <= rows.min() and rows.max() < r1 and c0 <= cols.min() and cols.max() < c1
    # Painted width close to the requested diameter.
    alpha = 1.0 - image[0, :, 60:100]
    width = (alpha.sum(0) / alpha.amax(0)).mean()
    assert 9.0 < width < 15.0


@needs_mypaint
@pytest.mark.parametrize("brush", ["deevad/brush", "classic/pen", "tanda/oil-03-paint"])
def test_a_dab_paints_a_disc(brush):
    medium = make_medium(f"mypaint:{brush}", 64, 64)
    medium.draw(
        torch.tensor([[32.0, 32.0]]), torch.tensor([[32.0, 32.0]]), torch.tensor([20.0]), torch.zeros(1, 3)
    )
    dark = (medium.image() < 0.5).all(0)
    assert dark[28:37, 28:37].float().mean() > 0.8
    rows, cols = dark.nonzero(as_tuple=True)
    assert rows.min() >= 32 - 16 and rows.max() <= 32 + 16 and cols.min() >= 32 - 16 and cols.max() <= 32 + 16


@needs_mypaint
@pytest.mark.parametrize("brush", ["deevad/brush", "tanda/oil-03-paint", "classic/charcoal"])
def test_strokes_stay_within_the_stroke_margin(brush):
    from paint_rl.render.geometry import capsule_distance, pixel_grid

    g = torch.Generator().manual_seed(1)
    p0 = 40 + torch.rand(6, 2, generator=g) * 80
    p1 = 40 + torch.rand(6, 2, generator=g) * 80
    width = 4 + torch.rand(6, generator=g) * 26
    medium = make_medium(f"mypaint:{brush}", 160, 160)
    assert medium.margin >= 0 and medium.reach >= 1.0
    medium.draw(p0, p1, width, torch.zeros(6, 3))
    rows, cols = pixel_grid(160, 160, None, torch.device("cpu"), torch.float32)
    distance = capsule_distance(p0, p1, rows, cols)  # (6, H, W)
    margin = torch.tensor([medium.stroke_margin(float(w)) for w in width])[:, None, None]
    inside_some = (distance <= margin).any(0)
    changed = (medium.image() < 1.0).any(0)
    assert changed.any() and not (changed & ~inside_some).any()


@needs_mypaint
def test_reads_back_the_right_colours():
    colours = torch.tensor(
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.5, 0.5], [0.9, 0.7, 0.1], [0.2, 0.4, 0.6]]
    )
    n = len(colours)
    rows = torch.arange(n, dtype=torch.float32) * 24 + 16
    medium = make_medium("mypaint", 24 * n + 8, 200)
    medium.draw(
        torch.stack([rows, torch.full((n,), 20.0)], 1),
        torch.stack([rows, torch.full((n,), 180.0)], 1),
        torch.full((n,), 14.0),
        colours,
    )
    for i, colour in enumerate(colours):
        r = int(rows[i])
        patch = medium.read(r - 2, 60, r + 3, 140)
        assert patch.shape == (3, 5, 80)
        torch.testing.assert_close(patch.mean((1, 2)), colour, atol=0.02, rtol=0)
    blank = medium.read(0, 190, 24 * n + 8, 200)
    assert torch.equal(blank, torch.ones_like(blank))


@needs_mypaint
def test_read_matches_image_across_tiles():
    medium = make_medium("mypaint:tanda/oil-03-paint", 150, 210)  # 3 x 4 tiles, partial ones at the edges
    g = torch.Generator().manual_seed(0)
    p0 = torch.rand(20, 2, generator=g) * torch.tensor([150.0, 210.0])
    p1 = p0 + (torch.rand(20, 2, generator=g) - 0.5) * 80
    medium.draw(p0, p1, 4 + torch.rand(20, generator=g) * 20, torch.rand(20, 3, generator=g), 0.8)
    image = medium.image()
    assert (image < 0.99).any(0).float().mean() > 0.1
    for r0, c0, r1, c1 in [(0, 0, 150, 210), (60, 60, 70, 130), (63, 63, 65, 65), (100, 190, 150, 210)]:
        assert torch.equal(medium.read(r0, c0, r1, c1), image[:, r0:r1, c0:c1])
    assert medium.read(140, 200, 400, 400).shape == (3, 10, 10)  # clipped to the canvas
    medium.clear()
    assert torch.equal(medium.image(), torch.ones(3, 150, 210))


@needs_mypaint
@pytest.mark.parametrize("brush", ["classic/pen", "tanda/oil-03-paint", "classic/charcoal"])
def test_same_strokes_same_image(brush):
    g = torch.Generator().manual_seed(0)
    p0, p1 = torch.rand(8, 2, generator=g) * 64, torch.rand(8, 2, generator=g) * 64
    width, color = 2 + torch.rand(8, generator=g) * 12, torch.rand(8, 3, generator=g)
    a, b = make_medium(f"mypaint:{brush}", 64, 64), make_medium(f"mypaint:{brush}", 64, 64)
    a.draw(p0, p1, width, color)
    for i in range(8):  # one by one
        b.draw(p0[i : i + 1], p1[i : i + 1], width[i : i + 1], color[i : i + 1])
    assert torch.equal(a.image(), b.image())
    assert (a.image() < 0.99).any()


@needs_mypaint
def test_bad_input():
    medium = make_medium("mypaint:classic/pen", 16, 16)
    with pytest.raises(ValueError, match="p1 holds NaN"):
        medium.draw(torch.ones(1, 2), torch.tensor([[float("nan"), 1.0]]), torch.ones(1), torch.ones(1, 3))
    with pytest.raises(ValueError, match="pressure"):
        make_medium("mypaint", 8, 8, pressure=2.0)


@needs_mypaint
def test_closed_loop_painting_lowers_the_loss():
    """A greedy loop that observes MyPaint's own canvas at every step halves the loss of the blank canvas."""
    target = torch.from_numpy(synthetic_images(1, 64, seed=2)[0]).permute(2, 0, 1).float() / 255
    medium = make_medium("mypaint", 64, 64)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny tensors: thread start-up would dominate on a loaded machine
    try:
        losses = greedy_paint(medium, target, 30, seed=0)
    finally:
        torch.set_num_threads(threads)
    blank = float(l2_loss(torch.ones(1, 3, 64, 64), target[None]))
    assert losses[0] == pytest.approx(blank)
    assert losses[-1] == pytest.approx(float(l2_loss(medium.image()[None], target[None])))
    assert losses[-1] < 0.5 * blank


@needs_mypaint
def test_runtime_painter_on_mypaint_closed_loop(tmp_path):
    """The runtime painter observes the MyPaint canvas; its stroke list replays on MyPaint."""
    from paint_rl.painter.painter import paint_image
    from paint_rl.render.strokes import StrokeList

    image = synthetic_images(1, size=96, seed=3)[0]
    medium = make_medium("mypaint", 96, 96)
    metrics = paint_image(image, strokes=120, out_dir=tmp_path / "out", medium=medium, progress=False, seed=0)
    assert metrics["cumulative_reward"] > 30.0
    strokes = StrokeList.load(tmp_path / "out" / "strokes.npz")
    assert strokes.brush == f"mypaint:{mypaint.DEFAULT_BRUSH}"
    replay = strokes.render()
    from PIL import Image

    painted = (
        torch.from_numpy(np.asarray(Image.open(tmp_path / "out" / "painting.png"))).permute(2, 0, 1) / 255.0
    )
    assert (replay - painted).abs().mean() < 0.01
