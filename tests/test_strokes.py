import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch
from PIL import Image

from paint_rl.render.media import TensorMedium, read_windows
from paint_rl.render.raster import draw_strokes
from paint_rl.render.strokes import StrokeList, write_svg, write_timelapse


def _random_strokes(n=40, h=60, w=80, seed=0) -> StrokeList:
    g = torch.Generator().manual_seed(seed)
    p0 = torch.rand((n, 2), generator=g) * torch.tensor([h - 1.0, w - 1.0])
    p1 = (p0 + (torch.rand((n, 2), generator=g) - 0.5) * 30).clamp(min=0)
    return StrokeList(
        p0,
        p1,
        1 + torch.rand(n, generator=g) * 8,
        torch.rand((n, 3), generator=g),
        0.5 + torch.rand(n, generator=g) / 2,
        torch.randint(1, 4, (n,), generator=g, dtype=torch.int32),
        h,
        w,
    )


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_save_load_round_trip_is_exact(tmp_path, suffix):
    strokes = _random_strokes()
    back = StrokeList.load(strokes.save(tmp_path / f"s{suffix}"))
    for key in StrokeList._tensor_fields():
        assert torch.equal(getattr(back, key), getattr(strokes, key)), key
    assert (back.height, back.width_px, back.brush) == (60, 80, "round")


def test_empty_list_round_trip(tmp_path):
    for suffix in (".npz", ".json"):
        back = StrokeList.load(StrokeList.empty(5, 7).save(tmp_path / f"e{suffix}"))
        assert len(back) == 0 and back.p0.shape == (0, 2)


def test_load_rejects_other_files(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text('{"hello": 1}')
    with pytest.raises(ValueError, match="not a paint_rl stroke list"):
        StrokeList.load(bad)
    junk = tmp_path / "x.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a paint_rl stroke list"):
        StrokeList.load(junk)


def test_bad_shapes_are_refused():
    s = _random_strokes(5)
    with pytest.raises(ValueError, match="width"):
        StrokeList(s.p0, s.p1, s.width[:3], s.color, s.alpha, s.scale, 60, 80)


def test_render_matches_draw_strokes():
    s = _random_strokes()
    expected = draw_strokes(torch.ones(3, 60, 80), s.p0, s.p1, s.width, s.color, s.alpha)
    assert torch.equal(s.render(), expected)


def test_medium_batched_draw_equals_sequential():
    # strokes in disjoint boxes take the batched path; the result must equal draw_strokes
    n = 12
    rows = torch.arange(n) // 4 * 30 + 12.0
    cols = torch.arange(n) % 4 * 30 + 12.0
    p0 = torch.stack([rows, cols], 1)
    p1 = p0 + torch.tensor([[3.0, -4.0]])
    width = torch.full((n,), 7.0)
    color = torch.rand(n, 3)
    medium = TensorMedium(100, 130)
    medium.draw(p0, p1, width, color, 0.8)
    expected = draw_strokes(torch.ones(3, 100, 130), p0, p1, width, color, 0.8)
    assert torch.equal(medium.image(), expected)
    assert (medium.image() < 1).any()


def test_read_windows_pads_outside_with_zero():
    medium = TensorMedium(20, 30)
    out = read_windows(medium, torch.tensor([[-5, 25]]), 10, 10)
    assert out.shape == (1, 3, 10, 10)
    assert torch.all(out[0, :, :5] == 0) and torch.all(out[0, :, :, 5:] == 0)
    assert torch.all(out[0, :, 5:, :5] == 1)


def test_svg_parses_and_holds_every_stroke(tmp_path):
    s = _random_strokes(25)
    root = ET.parse(write_svg(s, tmp_path / "p.svg")).getroot()
    assert root.get("viewBox") == "0 0 80 60"
    lines = root.findall(".//{http://www.w3.org/2000/svg}line")
    assert len(lines) == 25
    first = lines[0]
    assert float(first.get("x1")) == pytest.approx(float(s.p0[0, 1]) + 0.5, abs=1e-3)
    assert float(first.get("stroke-width")) == pytest.approx(float(s.width[0]), abs=1e-3)
    assert float(first.get("stroke-opacity")) == pytest.approx(float(s.alpha[0]), abs=1e-4)
    assert root.find(".//{http://www.w3.org/2000/svg}g").get("stroke-linecap") == "round"


def test_timelapse_gif_frames_and_size(tmp_path):
    s = _random_strokes(40)
    path = write_timelapse(s, tmp_path / "t.gif", frames=8, max_side=40, final_hold=0)
    with Image.open(path) as gif:
        assert max(gif.size) <= 40
        assert gif.n_frames == 1 + 8  # blank canvas, then one frame per 5 strokes
        gif.seek(gif.n_frames - 1)
        last = torch.tensor(np.array(gif.convert("RGB")), dtype=torch.float32)
    assert last.mean() < 255  # strokes are visible on the last frame
