"""Every registered brush: coverage range, locality, batch == one by one, boxes == full canvas, env."""

from __future__ import annotations

import pytest
import torch

from paint_rl.envs.painting_env import make_env
from paint_rl.render.brushes import BRUSHES, BristleBrush, Brush, SoftBrush, WatercolorBrush, get_brush
from paint_rl.render.geometry import capsule_distance, pixel_grid
from paint_rl.render.raster import draw_strokes, render_strokes

NAMES = sorted(BRUSHES)


@pytest.fixture(autouse=True)
def _one_thread():
    """Small tensors: on a loaded machine, intra-op thread hand-offs cost more than the work."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _strokes(n: int, size: int, seed: int = 0):
    """Random strokes, including a dot (zero length), a hairline and a stroke leaving the canvas."""
    g = torch.Generator().manual_seed(seed)
    p0 = torch.rand(n, 2, generator=g) * (size - 1)
    p1 = p0 + (torch.rand(n, 2, generator=g) - 0.5) * size * 0.6
    width = 1.0 + torch.rand(n, generator=g) * size * 0.3
    color = torch.rand(n, 3, generator=g)
    p1[0] = p0[0]  # a dot
    width[1] = 0.5  # a hairline
    p1[2] = torch.tensor([-5.0, size + 4.0])  # partly outside
    return p0, p1, width, color


def _background(n: int, size: int, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 3, size, size, generator=g)


@pytest.mark.parametrize("name", NAMES)
def test_coverage_in_unit_range(name):
    brush = get_brush(name)
    p0, p1, width, _ = _strokes(16, 48)
    rows, cols = pixel_grid(48, 48, None, torch.device("cpu"), torch.float32)
    cov = brush.coverage(p0, p1, width, rows, cols)
    assert cov.shape == (16, 48, 48)
    assert torch.isfinite(cov).all()
    assert cov.min() >= 0.0 and cov.max() <= 1.0
    assert (cov.flatten(1).amax(1)[3:] > 0.2).all(), "every ordinary stroke should paint something"


@pytest.mark.parametrize("name", NAMES)
def test_stroke_changes_only_pixels_near_its_path(name):
    brush = get_brush(name)
    size = 48
    p0, p1, width, color = _strokes(12, size)
    canvas = _background(12, size)
    out = render_strokes(canvas, p0, p1, width, color, brush=brush)
    rows, cols = pixel_grid(size, size, None, canvas.device, canvas.dtype)
    far = capsule_distance(p0, p1, rows, cols) > brush.margin(width)[:, None, None]
    changed = (out != canvas).any(dim=1)
    assert not (changed & far).any(), "a pixel beyond brush.margin(width) changed"
    assert changed[3:].flatten(1).any(1).all()
    assert out.min() >= 0.0 and out.max() <= 1.0


@pytest.mark.parametrize("name", NAMES)
def test_batch_equals_one_by_one(name):
    brush = get_brush(name)
    p0, p1, width, color = _strokes(8, 40, seed=3)
    canvas = _background(8, 40, seed=4)
    alpha = torch.linspace(0.3, 1.0, 8)
    batch = render_strokes(canvas, p0, p1, width, color, alpha, brush=brush)
    for i in range(8):
        s = slice(i, i + 1)
        one = render_strokes(canvas[s], p0[s], p1[s], width[s], color[s], alpha[s], brush=brush)
        torch.testing.assert_close(batch[s], one, rtol=0, atol=1e-6)
    again = render_strokes(canvas, p0, p1, width, color, alpha, brush=get_brush(name))
    assert torch.equal(batch, again), "re-rendering must reproduce the image"


@pytest.mark.parametrize("name", NAMES)
def test_draw_strokes_boxes_match_full_canvas(name):
    """``draw_strokes`` paints only each stroke's box: the result must equal whole-canvas painting."""
    brush = get_brush(name)
    h, w = 50, 70
    g = torch.Generator().manual_seed(5)
    p0 = torch.rand(10, 2, generator=g) * torch.tensor([h - 1.0, w - 1.0])
    p1 = p0 + (torch.rand(10, 2, generator=g) - 0.5) * 30
    width = 2.0 + torch.rand(10, generator=g) * 16
    color = torch.rand(10, 3, generator=g)
    boxed = draw_strokes(torch.ones(3, h, w), p0, p1, width, color, 0.8, brush=brush)
    full = torch.ones(1, 3, h, w)
    for i in range(10):
        s = slice(i, i + 1)
        full = render_strokes(full, p0[s], p1[s], width[s], color[s], 0.8, brush=brush)
    torch.testing.assert_close(boxed, full[0], rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_env_runs_with_brush(name, bank):
    env = make_env(2, references=bank, brush=name, seed=0)
    assert env.base_env.brush.name == name
    td = env.rollout(3)
    canvas = td["next", "canvas"]
    assert canvas.min() >= 0.0 and canvas.max() <= 1.0
    assert (canvas[:, -1] != td["canvas"][:, 0]).any()


def test_watercolor_darkens_and_has_darker_edges():
    brush = WatercolorBrush(wobble=0.0)
    canvas = torch.full((1, 3, 41, 81), 0.6)
    p0, p1 = torch.tensor([[20.0, 20.0]]), torch.tensor([[20.0, 60.0]])
    out = render_strokes(canvas, p0, p1, torch.tensor([24.0]), torch.tensor([[1.0, 1.0, 1.0]]), brush=brush)
    torch.testing.assert_close(out, canvas)  # a white glaze changes nothing
    out = render_strokes(canvas, p0, p1, torch.tensor([24.0]), torch.tensor([[0.0, 0.0, 0.0]]), brush=brush)
    assert (out <= canvas).all()
    centre = out[0, 0, 20, 30:50].mean()
    edge = out[0, 0, 10, 30:50].mean()  # two pixels inside the 12-px radius
    assert edge < centre < 0.6


def test_bristle_streaks_and_dry_end():
    brush = BristleBrush()
    rows, cols = pixel_grid(41, 121, None, torch.device("cpu"), torch.float32)
    p0, p1 = torch.tensor([[20.0, 15.0]]), torch.tensor([[20.0, 105.0]])
    cov = brush.coverage(p0, p1, torch.tensor([24.0]), rows, cols)[0]
    start = cov[12:29, 20:40]
    assert start.std(dim=0).mean() > 0.05, "bristles should streak across the stroke"
    assert cov[12:29, 20:40].mean() > cov[12:29, 100:110].mean(), "paint should run out towards the end"


def test_soft_falls_off_smoothly():
    cov = SoftBrush(0.3).coverage(
        torch.tensor([[20.0, 20.0]]),
        torch.tensor([[20.0, 20.0]]),
        torch.tensor([30.0]),
        *pixel_grid(41, 41, None, torch.device("cpu"), torch.float32),
    )[0, 20, 20:41]
    assert cov[0] == 1.0 and cov[16] == 0.0
    assert (cov[1:] <= cov[:-1]).all()
    assert ((cov > 0.05) & (cov < 0.95)).sum() >= 6, "the falloff should span several pixels"


def test_unknown_brush_and_bad_parameters():
    with pytest.raises(ValueError, match="unknown brush 'oil'.*bristle"):
        get_brush("oil")
    with pytest.raises(ValueError, match="hardness"):
        SoftBrush(1.0)
    with pytest.raises(ValueError, match="density"):
        WatercolorBrush(density=0.9, rim=0.5)
    with pytest.raises(ValueError, match="spacing"):
        BristleBrush(spacing=0)
    assert isinstance(get_brush(None), Brush) and get_brush(None).name == "round"
