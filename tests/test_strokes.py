import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch
from PIL import Image

from paint_rl.render.brushes import get_brush
from paint_rl.render.media import TensorMedium, read_windows
from paint_rl.render.raster import draw_strokes
from paint_rl.render.strokes import BATCHED_BRUSHES, StrokeList, _scaled, write_svg, write_timelapse
from tests.conftest import MinimalMedium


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


def test_a_failed_save_keeps_the_old_files(tmp_path, monkeypatch):
    """Stroke lists and SVGs are written atomically: a full disk leaves the old file, no temporary."""
    from paint_rl.render import files

    old = _random_strokes(seed=1)
    paths = [old.save(tmp_path / "s.npz"), old.save(tmp_path / "s.json"), write_svg(old, tmp_path / "s.svg")]
    before = {p: p.read_bytes() for p in paths}

    def full_disk(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", full_disk)
    new = _random_strokes(seed=2)
    for path in paths:
        with pytest.raises(OSError, match="No space"):
            write_svg(new, path) if path.suffix == ".svg" else new.save(path)
    assert {p: p.read_bytes() for p in paths} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json", "s.npz", "s.svg"]
    assert torch.equal(StrokeList.load(tmp_path / "s.npz").p0, old.p0)
    with pytest.raises(ValueError, match="saved as .npz or .json"):
        new.save(tmp_path / "s.txt")
    assert not (tmp_path / "s.txt").exists()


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


def _overlapping_strokes(n=150, h=50, w=70, seed=1, alpha=None) -> StrokeList:
    """Strokes crowded on a small canvas, many overlapping, some partly outside it, a few dots."""
    g = torch.Generator().manual_seed(seed)
    p0 = torch.rand((n, 2), generator=g) * torch.tensor([h + 10.0, w + 10.0]) - 5
    p1 = p0 + (torch.rand((n, 2), generator=g) - 0.5) * 40
    p1[::17] = p0[::17]  # dots
    width = 0.5 + torch.rand(n, generator=g) * 12
    a = torch.ones(n) if alpha is None else alpha + (1 - alpha) * torch.rand(n, generator=g)
    color = torch.rand((n, 3), generator=g)
    return StrokeList(p0, p1, width, color, a, torch.ones(n, dtype=torch.int32), h, w)


@pytest.mark.parametrize(
    "brush, alpha", [("round", None), ("round", 0.3), ("soft", None), ("watercolor", 0.5), ("bristle", None)]
)
@pytest.mark.parametrize("max_side", [70, 33])
def test_timelapse_replay_gives_the_rendered_pixels(brush, alpha, max_side):
    """The per-pixel replay gives exactly the pixels of rendering the strokes in order."""
    from paint_rl.render.images import to_hwc8
    from paint_rl.render.strokes import _replay_frames

    s = _overlapping_strokes(alpha=alpha)
    s.brush = brush
    frames = list(_replay_frames(s, 7, max_side))
    every = -(-len(s) // 7)
    assert len(frames) == 1 + 7
    scale = min(1.0, max_side / 70)
    for k, frame in enumerate(frames):
        expected = to_hwc8(s.render(scale=scale, stop=k * every))
        assert np.array_equal(frame, expected), k


def test_row_spans_hold_every_covered_pixel():
    from paint_rl.render.brushes import BRUSHES
    from paint_rl.render.geometry import pixel_grid, stroke_box
    from paint_rl.render.strokes import row_spans

    s = _overlapping_strokes(200, seed=4)
    h, w = s.height, s.width_px
    for name, cls in BRUSHES.items():
        brush = cls()
        sid, row, col0, count = row_spans(s.p0, s.p1, brush.margin(s.width), h, w)
        inside = torch.zeros(len(s), h, w, dtype=torch.bool)
        for i, r, c, k in zip(
            sid.tolist(), row.long().tolist(), col0.long().tolist(), count.tolist(), strict=True
        ):
            inside[i, r, c : c + k] = True
        rows, cols = pixel_grid(h, w, None, "cpu", torch.float32)
        covered = brush.coverage(s.p0, s.p1, s.width, rows, cols) > 0
        assert not (covered & ~inside).any(), name
        # and the spans are tighter than the boxes
        boxes = stroke_box(s.p0, s.p1, s.width, h, w, brush.margin(s.width))
        box_area = ((boxes[:, 2] - boxes[:, 0]).clamp_min(0) * (boxes[:, 3] - boxes[:, 1]).clamp_min(0)).sum()
        assert int(count.sum()) < 0.8 * int(box_area), name


def _gif_frames(path) -> list[np.ndarray]:
    with Image.open(path) as gif:
        out = []
        for i in range(gif.n_frames):
            gif.seek(i)
            out.append(np.array(gif.convert("RGB")).astype(np.int64))
    return out


def test_timelapse_gif_shows_the_replayed_frames(tmp_path):
    """Each GIF frame (only its changed pixels stored, the rest transparent) decodes to the
    replayed frame through the shared palette (as the writer before issue 13 wrote every pixel),
    and the replayed last frame is the exact rendering."""
    from paint_rl.render.images import to_hwc8
    from paint_rl.render.strokes import _palette, _palette_lut, _replay_frames

    s = _overlapping_strokes(300, h=60, w=90, seed=2)
    path = write_timelapse(s, tmp_path / "t.gif", frames=9, max_side=90, final_hold=0)
    decoded = _gif_frames(path)
    replayed = list(_replay_frames(s, 9, 90))
    assert len(decoded) == len(replayed) == 10
    palette = _palette(replayed[-1], 255)
    lut = _palette_lut(palette).numpy()
    for gif_frame, frame in zip(decoded, replayed, strict=True):
        q = (frame >> 3).astype(np.int64)
        expected = palette[lut[(q[..., 0] << 10) | (q[..., 1] << 5) | q[..., 2]]]
        assert np.array_equal(gif_frame, expected)
    exact = to_hwc8(s.render())
    assert np.array_equal(replayed[-1], exact)  # the replay is exact, the palette is the only loss
    assert np.abs(decoded[-1] - exact.astype(np.int64)).mean() < 4.0
    # frames after the first mark a transparent index (graphic control extensions: 21 f9 04 flags ...)
    data = path.read_bytes()
    controls = [i for i in range(len(data) - 7) if data[i : i + 3] == b"\x21\xf9\x04"]
    assert len(controls) == 10
    assert all(data[i + 3] & 1 and data[i + 6] == len(palette) for i in controls)


def test_timelapse_of_no_strokes(tmp_path):
    s = StrokeList.empty(20, 30)
    frames = _gif_frames(write_timelapse(s, tmp_path / "t.gif", frames=5))
    assert len(frames) == 1 and (frames[0] == 255).all()


def test_timelapse_on_another_medium(tmp_path, monkeypatch):
    """A medium other than the tensor one (MyPaint) is replayed frame by frame through its own
    draw and image; the GIF is the same."""
    from paint_rl.render import media

    s = _overlapping_strokes(60)
    expected = _gif_frames(write_timelapse(s, tmp_path / "a.gif", frames=6, max_side=50))
    monkeypatch.setattr(media, "make_medium", lambda spec, h, w: MinimalMedium(h, w))
    got = _gif_frames(write_timelapse(s, tmp_path / "b.gif", frames=6, max_side=50))
    assert len(got) == len(expected) == 7
    assert all(np.array_equal(a, b) for a, b in zip(got, expected, strict=True))


def test_svg_line_format(tmp_path):
    s = _random_strokes(3)
    s.color[1] = torch.tensor([1.0, 0.5, 0.0])
    text = write_svg(s, tmp_path / "p.svg").read_text()
    line = text.splitlines()[5]
    x1 = float(s.p0[1, 1]) + 0.5
    assert line.startswith(f'<line x1="{x1:.3f}" ')
    assert 'stroke="#ff8000"' in line and line.endswith(f'stroke-opacity="{float(s.alpha[1]):.4f}"/>')
    assert text.endswith("</g>\n</svg>\n")


@pytest.mark.parametrize("brush, alpha", [("round", None), ("round", 0.3), ("soft", None), ("soft", 0.5)])
def test_batched_render_gives_draw_strokes_pixels_to_the_last_bit(brush, alpha):
    assert brush in BATCHED_BRUSHES
    s = _overlapping_strokes(alpha=alpha)
    s.brush = brush
    g = torch.Generator().manual_seed(3)
    start_canvas = torch.rand(3, s.height, s.width_px, generator=g)
    for start, stop, scale in [(0, None, 1.0), (20, 110, 1.0), (0, None, 0.47)]:
        canvas = start_canvas if scale == 1.0 else None
        got = s.render(None if canvas is None else canvas.clone(), start=start, stop=stop, scale=scale)
        p0, p1, width = _scaled(s, slice(start, stop), scale)
        base = canvas.clone() if canvas is not None else torch.ones(3, *got.shape[1:])
        want = draw_strokes(
            base, p0, p1, width, s.color[start:stop], s.alpha[start:stop], brush=get_brush(brush)
        )
        assert torch.equal(got, want), (start, stop, scale)
