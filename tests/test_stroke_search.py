"""The whole-image greedy search painter (paint_rl.painter.stroke_search) and the fast time-lapse."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from paint_rl.cli.paint import default_threads
from paint_rl.painter.agents import GreedyAgent
from paint_rl.painter.painter import Painter, PainterConfig
from paint_rl.painter.stroke_search import SearchConfig, StrokeSearch
from paint_rl.render.geometry import capsule_distance
from paint_rl.render.images import to_hwc8
from paint_rl.render.strokes import StrokeList, _replay_frames, write_timelapse
from tests.conftest import MinimalMedium, synthetic_images
from tests.extras import needs


@pytest.fixture(scope="module")
def target() -> torch.Tensor:
    image = synthetic_images(1, size=120, seed=3)[0][:, :104]  # 120 x 104, not square
    return torch.from_numpy(image).permute(2, 0, 1).float() / 255


def test_search_paints_and_the_stroke_list_reproduces_the_canvas(target):
    result = Painter(StrokeSearch(seed=1), seed=1).paint(target, 400)
    assert len(result.strokes) == 400
    assert result.loss < 0.2 * result.initial_loss
    true = float(((result.image - result.target) ** 2).mean())
    assert result.loss == pytest.approx(true, rel=1e-5)
    assert torch.equal(result.strokes.render(), result.image)  # exactly, not within rounding
    # the batches the painter reports hold strokes with disjoint boxes
    assert result.batches[0] == 0 and result.batches == sorted(result.batches)


def test_the_grids_margins_stay_small():
    """The full-resolution grids need a margin only for the crops at q = 1 and the coarsest q's
    rounding, not for the first strokes' reach (which once made them 3.6 times the image at 12
    MP): strokes are drawn in regions inside the grid, and the painting is still exact."""
    image = synthetic_images(1, size=240, seed=4)[0][:, :180]  # 240 x 180
    target = torch.from_numpy(image).permute(2, 0, 1).float() / 255
    search = StrokeSearch(seed=3)
    result = Painter(search, PainterConfig(polish=0), seed=3).paint(target, 600)
    assert torch.equal(result.strokes.render(), result.image)
    q0, _, _ = search._geometry(search.cfg.first * 180)
    m = search.canvas.m
    assert q0 < m <= 0.25 * 180  # the first strokes reach about half the short side
    assert {search.canvas.m, search.tgt.m, search.inside.m, search.sq.m} == {m}
    assert result.loss == pytest.approx(float(((result.image - target) ** 2).mean()), rel=1e-5)


def test_a_medium_without_a_tensor_canvas_gives_the_same_painting(target):
    plain = PainterConfig(polish=0)  # polish needs the default medium
    a = Painter(StrokeSearch(seed=0), plain).paint(target, 300)
    b = Painter(StrokeSearch(seed=0), plain).paint(target, 300, medium=MinimalMedium(*target.shape[1:]))
    assert torch.equal(a.image, b.image)


def _colour_error(strokes: StrokeList, target: torch.Tensor) -> torch.Tensor:
    """For each stroke that shows on more than 3 pixels of the painting, the largest channel
    difference between its colour and the mean colour of the target where it shows (its coverage
    times what the later strokes leave visible: what a person sees of it)."""
    h, w = target.shape[1:]
    rows = torch.arange(h, dtype=torch.float32).view(1, h, 1)
    cols = torch.arange(w, dtype=torch.float32).view(1, 1, w)
    cover = (
        strokes.width[:, None, None] / 2 + 0.5 - capsule_distance(strokes.p0, strokes.p1, rows, cols)
    ).clamp(0, 1)
    shows = torch.empty_like(cover)
    clear = torch.ones(h, w)
    for i in range(cover.shape[0] - 1, -1, -1):  # from the last stroke down
        shows[i] = cover[i] * clear
        clear = clear * (1 - cover[i])
    mean = torch.einsum("nhw,chw->nc", shows, target) / shows.sum((1, 2))[:, None].clamp_min(1e-6)
    return (strokes.color - mean).abs().amax(1)[shows.sum((1, 2)) > 3]


def test_no_stroke_of_a_wrong_colour(target):
    plain = Painter(StrokeSearch(seed=0), PainterConfig(polish=0)).paint(target, 300).strokes
    assert float(_colour_error(plain, target).max()) < 0.2
    polished = Painter(StrokeSearch(seed=0)).paint(target, 300).strokes  # the default: polished
    assert float(_colour_error(polished, target).max()) < 0.2
    # the windowed search with random-colour candidates keeps strokes far from the target's colour
    # (with half its candidates in their least-squares colour, it still did under uniform brush
    # starts; under the error-drawn ones, the default since session 16, they win more often)
    theirs = Painter(GreedyAgent(k=16, seed=0, color_fraction=0.0), seed=0).paint(target, 300).strokes
    assert float(_colour_error(theirs, target).max()) > 0.3


def test_stroke_sizes_follow_the_budget(target):
    plain = PainterConfig(polish=0)  # the search's own sizes
    small = Painter(StrokeSearch(seed=0), plain).paint(target, 40).strokes
    large = Painter(StrokeSearch(seed=0), plain).paint(target, 1500).strokes
    assert float(small.width.max()) >= 0.5 * min(target.shape[1:]) / 8  # starts at short side / 8
    assert float(small.width.mean()) > 2 * float(large.width.mean())  # a large budget ends in detail
    assert float(large.width[-100:].mean()) < 4


def test_effort_follows_the_budget():
    cfg = SearchConfig()
    lean, rich = cfg.resolved(20_000), cfg.resolved(5000)
    assert (lean.k, lean.refine, lean.rounds, lean.length) == (8, 8, 1, 2.0)
    assert (rich.k, rich.refine, rich.rounds, rich.length) == (32, 16, 4, 4.0)
    assert cfg.resolved(100).k == cfg.resolved(40_000).k * 4 == 32
    mid = cfg.resolved(10_000)
    assert lean.k < mid.k < rich.k
    assert SearchConfig(k=5).resolved(1000).k == 5  # explicit values stay
    with pytest.raises(ValueError, match="k must be"):
        StrokeSearch(SearchConfig(k=0))


def _random_strokes(n: int, h: int = 90, w: int = 120, seed: int = 0) -> StrokeList:
    g = torch.Generator().manual_seed(seed)
    size = torch.tensor([h, w], dtype=torch.float32)
    p0 = torch.rand(n, 2, generator=g) * size
    p1 = p0 + (torch.rand(n, 2, generator=g) - 0.5) * 30
    return StrokeList(
        p0,
        p1,
        1 + 10 * torch.rand(n, generator=g),
        torch.rand(n, 3, generator=g),
        torch.ones(n),
        torch.ones(n, dtype=torch.int32),
        h,
        w,
    )


@pytest.mark.parametrize("hints", [None, [0, 7, 30]])
def test_timelapse_frames_replay_the_strokes_in_order(hints):
    strokes = _random_strokes(120)  # overlapping strokes: the replay must cut them into runs
    frames = list(_replay_frames(strokes, 10, 60, runs=hints))
    assert len(frames) == 1 + 10
    scale = 60 / 120
    assert np.array_equal(frames[-1], to_hwc8(strokes.render(scale=scale)))
    assert np.array_equal(frames[3], to_hwc8(strokes.render(scale=scale, stop=36)))


@needs("av", "video")
def test_timelapse_mp4(tmp_path):
    path = write_timelapse(_random_strokes(40), tmp_path / "t.mp4", frames=8, max_side=61)
    import av

    with av.open(str(path)) as video:
        assert sum(1 for _ in video.decode(video=0)) >= 9


def test_default_threads_back_off_on_a_busy_machine():
    assert default_threads("0.10 0.20 0.30 1/300 4242", cores=2) == 2  # only this process runs
    assert default_threads("0.10 0.20 0.30 3/300 4242", cores=2) == 1  # two others are runnable
    assert default_threads("3.50 3.20 3.00 1/300 4242", cores=2) == 1  # busy in the last minute
    assert default_threads("0.00 0.00 0.00 1/300 4242", cores=1) == 1
