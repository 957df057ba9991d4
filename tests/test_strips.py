"""The whole-image search on several processes (paint_rl.painter.strips)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import paint_rl.painter.painter as painter_module
from paint_rl.painter import strips
from paint_rl.painter.painter import Painter
from paint_rl.painter.stroke_search import StrokeSearch
from paint_rl.render.media import TensorMedium
from tests.conftest import synthetic_images


@pytest.fixture(scope="module")
def target() -> torch.Tensor:
    image = synthetic_images(1, size=140, seed=5)[0][:96]  # 96 x 140: strips side by side
    return torch.from_numpy(image).permute(2, 0, 1).float() / 255


def test_strips_cut_the_longer_side_and_respect_the_minimum():
    assert strips.strips_for(800, 1000, 2) == [(0, 800, 0, 500), (0, 800, 500, 1000)]
    assert strips.strips_for(1000, 800, 2) == [(0, 500, 0, 800), (500, 1000, 0, 800)]
    assert strips.strips_for(800, 1000, 1) == [(0, 800, 0, 1000)]
    assert strips.strips_for(300, 300, 2) == [(0, 300, 0, 300)]  # a half would be under MIN_STRIP
    assert strips.strips_for(100, 1000, 4) == [(0, 100, 0, 1000)]  # too thin to cut
    assert strips.seam_bands([(0, 80, 0, 50), (0, 80, 50, 100)], 80, 100, half=10) == [(0, 80, 40, 60)]
    assert strips.seam_bands([(0, 50, 0, 80), (50, 100, 0, 80)], 100, 80, half=10) == [(40, 60, 0, 80)]


@pytest.mark.parametrize("errors", [[1.0, 3.0], [0.0, 0.0], [5.0, 5.0, 1.0]])
def test_budgets_sum_to_the_budget(errors):
    out = strips._budgets(errors, 1001)
    assert sum(out) == 1001 and all(b >= 0 for b in out)


def test_strips_paint_exactly_what_their_stroke_list_replays(target, monkeypatch):
    _, h, w = target.shape
    layout = [(0, h, 0, 70), (0, h, 70, w)]
    medium = TensorMedium(h, w)
    parts, history, info = strips.paint_strips(StrokeSearch(seed=2), target, medium, 600, layout)
    assert info["strokes"] == sum(p[1].shape[0] for p in parts) and 0 < info["strokes"] <= 600
    loss = float((medium.canvas - target).square().mean())
    assert loss < 0.3 * float((1 - target).square().mean())
    assert history[-1][1] == info["strokes"]
    assert history[-1][2] == pytest.approx(loss, rel=1e-4)
    # the strokes, replayed in the returned order on a blank canvas, give the painting bit for bit
    replay = TensorMedium(h, w)
    for _, p0, p1, width, color, _ in parts:
        replay.draw(
            torch.from_numpy(p0), torch.from_numpy(p1), torch.from_numpy(width), torch.from_numpy(color), 1.0
        )
    assert torch.equal(replay.canvas, medium.canvas)
    # each stroke paints inside its strip (its reach, the round brush's width / 2 + 0.5, ends
    # before the first pixel past the seam at column 70) or inside the seam's band
    (band,) = strips.seam_bands(layout, h, w)
    for _, p0, p1, width, _, _ in parts:
        reach = width / 2 + 0.5
        lo = np.minimum(p0[:, 1], p1[:, 1]) - reach
        hi = np.maximum(p0[:, 1], p1[:, 1]) + reach
        left, right = hi <= 70, lo >= 69
        in_band = (lo >= band[2] - 1) & (hi <= band[3])
        assert bool((left | right | in_band).all())


def test_the_strips_batches_interleave_in_the_same_order_every_run(target):
    """The merged order follows each strip's progress, not the clock: two runs give one stroke list."""
    _, h, w = target.shape
    layout = [(0, h, 0, 70), (0, h, 70, w)]
    runs = [
        strips.paint_strips(StrokeSearch(seed=2), target, TensorMedium(h, w), 600, layout)[0]
        for _ in range(2)
    ]
    assert len(runs[0]) == len(runs[1])
    for a, b in zip(*runs, strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(a[1:5], b[1:5], strict=True))
    # both strips' strokes come early: the first half of the batches holds strokes of each strip
    first = runs[0][: len(runs[0]) // 2]
    sides = {
        bool((p0[:, 1] < 70).all()) for _, p0, *_ in first if (p0[:, 1] < 70).all() or (p0[:, 1] >= 70).all()
    }
    assert sides == {True, False}


def test_a_failing_strip_is_reported_with_its_traceback(target, monkeypatch):
    def broken(self, *args, **kwargs):
        raise ZeroDivisionError("boom in a strip")

    monkeypatch.setattr(StrokeSearch, "paint", broken)  # the forked children inherit it
    _, h, w = target.shape
    with pytest.raises(RuntimeError, match="(?s)strip 0 failed.*boom in a strip"):
        strips.paint_strips(StrokeSearch(), target, TensorMedium(h, w), 100, [(0, h, 0, 70), (0, h, 70, w)])


def test_the_painter_uses_strips_with_workers(target, monkeypatch):
    monkeypatch.setattr(strips, "MIN_STRIP", 40)
    monkeypatch.setattr(painter_module, "STRIP_STROKES", 100)
    one = Painter(StrokeSearch(seed=4), workers=1).paint(target, 500)
    two_painter = Painter(StrokeSearch(seed=4), workers=2)
    two = two_painter.paint(target, 500)
    assert two_painter.strips == 2
    assert len(two.strokes) <= 500 and torch.equal(two.strokes.render(), two.image)
    assert two.loss < 0.3 * two.initial_loss and one.loss < 0.3 * one.initial_loss
    assert two.history[-1]["strokes"] == len(two.strokes)


def test_workers_must_be_positive():
    with pytest.raises(ValueError, match="workers"):
        Painter(workers=0)
