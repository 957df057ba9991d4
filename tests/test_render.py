"""Renderer unit tests: a known stroke against an independent reference, width, colour, borders, range."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import paint_rl.render.raster as render
from paint_rl.envs.sim import ActionDecoder
from paint_rl.render.raster import draw_strokes, render_strokes, stroke_box


def reference_coverage(p0, p1, width, h, w):
    """Coverage of one capsule from first principles (numpy, point-to-segment distance)."""
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    d = b - a
    seg2 = d @ d
    t = np.zeros_like(rows) if seg2 == 0 else ((rows - a[0]) * d[0] + (cols - a[1]) * d[1]) / seg2
    t = np.clip(t, 0.0, 1.0)
    dist = np.hypot(rows - (a[0] + t * d[0]), cols - (a[1] + t * d[1]))
    return np.clip(width / 2 + 0.5 - dist, 0.0, 1.0)


def one(canvas, p0, p1, width, color, alpha=1.0):
    return render_strokes(
        canvas,
        torch.tensor([p0], dtype=torch.float32),
        torch.tensor([p1], dtype=torch.float32),
        torch.tensor([width], dtype=torch.float32),
        torch.tensor([color], dtype=torch.float32),
        alpha,
    )


def test_known_stroke_matches_reference_coverage():
    canvas = torch.ones(1, 3, 41, 41)
    out = one(canvas, (10.0, 5.0), (22.5, 31.0), 6.0, (0.0, 0.0, 0.0))
    cov = reference_coverage((10.0, 5.0), (22.5, 31.0), 6.0, 41, 41)
    np.testing.assert_allclose(out[0, 0].numpy(), 1.0 - cov, atol=1e-5)
    # Fully covered along the segment, untouched far from it.
    assert out[0, :, 10, 5].tolist() == [0.0, 0.0, 0.0]
    assert out[0, :, 16, 18].max() == 0.0
    assert out[0, :, 40, 0].tolist() == [1.0, 1.0, 1.0]


def test_coverage_area_is_the_capsule_area():
    canvas = torch.ones(1, 3, 64, 64)
    length, width = 30.0, 8.0
    out = one(canvas, (32.0, 17.0), (32.0, 17.0 + length), width, (0.0, 0.0, 0.0))
    area = float((1.0 - out[0, 0]).sum())
    r = width / 2
    assert area == pytest.approx(2 * r * length + math.pi * r * r, rel=0.02)


@pytest.mark.parametrize("width", [1.0, 2.0, 5.0, 8.5, 12.0])
def test_width_is_the_painted_thickness(width):
    canvas = torch.ones(1, 3, 41, 41)
    out = one(canvas, (20.0, 5.0), (20.0, 35.0), width, (0.0, 0.0, 0.0))
    thickness = float((1.0 - out[0, 0, :, 20]).sum())  # across the middle of a horizontal stroke
    assert thickness == pytest.approx(width, abs=1e-4)


def test_colour_and_alpha():
    canvas = torch.full((1, 3, 41, 41), 0.2)
    out = one(canvas, (20.0, 10.0), (20.0, 30.0), 7.0, (0.9, 0.5, 0.1))
    assert torch.allclose(out[0, :, 20, 20], torch.tensor([0.9, 0.5, 0.1]))
    half = one(torch.ones(1, 3, 41, 41), (20.0, 10.0), (20.0, 30.0), 7.0, (0.0, 0.0, 0.0), alpha=0.5)
    assert torch.allclose(half[0, :, 20, 20], torch.full((3,), 0.5))
    # Per-stroke alphas in a batch.
    out = render_strokes(
        torch.ones(2, 3, 9, 9),
        torch.full((2, 2), 4.0),
        torch.full((2, 2), 4.0),
        torch.full((2,), 5.0),
        torch.zeros(2, 3),
        torch.tensor([1.0, 0.25]),
    )
    assert out[:, 0, 4, 4].tolist() == pytest.approx([0.0, 0.75])


def test_dot_and_border_strokes():
    # A zero-length stroke is a disc.
    out = one(torch.ones(1, 3, 41, 41), (20.0, 20.0), (20.0, 20.0), 10.0, (0.0, 0.0, 0.0))
    assert float((1.0 - out[0, 0]).sum()) == pytest.approx(math.pi * 25, rel=0.03)
    # Endpoints on and beyond the border: the canvas is clipped, nothing fails.
    out = one(torch.ones(1, 3, 41, 41), (-6.0, -6.0), (0.0, 0.0), 6.0, (0.0, 0.0, 0.0))
    assert out[0, 0, 0, 0] == 0.0 and out[0, 0, 40, 40] == 1.0
    cov = reference_coverage((-6.0, -6.0), (0.0, 0.0), 6.0, 41, 41)
    np.testing.assert_allclose(out[0, 0].numpy(), 1.0 - cov, atol=1e-5)


def test_decoder_clamps_positions_into_the_canvas():
    dec = ActionDecoder(41, 20.0, (1.0, 12.0))
    pos = torch.tensor([[0.0, 40.0], [5.0, 5.0]])
    act = torch.tensor([[0.0, 1.0, 0.0, 0.1, 0.2, 0.3], [1.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
    p0, p1, width, color = dec(pos, act)
    assert p1.tolist() == [[0.0, 40.0], [25.0, 0.0]]
    assert width.tolist() == [1.0, 12.0]
    assert torch.equal(color, act[:, 3:])
    assert torch.equal(p0, pos)


def test_values_stay_in_unit_range():
    g = torch.Generator().manual_seed(0)
    b = 512
    canvas = torch.rand(b, 3, 41, 41, generator=g)
    for _ in range(5):
        p0 = torch.rand(b, 2, generator=g) * 60 - 10
        p1 = torch.rand(b, 2, generator=g) * 60 - 10
        width = torch.rand(b, generator=g) * 15 + 0.5
        color = torch.rand(b, 3, generator=g)
        alpha = torch.rand(b, generator=g)
        canvas = render_strokes(canvas, p0, p1, width, color, alpha)
        assert canvas.min() >= 0.0 and canvas.max() <= 1.0
        assert torch.isfinite(canvas).all()


def test_batch_equals_one_by_one_and_windows_equal_the_full_canvas():
    g = torch.Generator().manual_seed(1)
    canvas = torch.rand(4, 3, 30, 30, generator=g)
    p0, p1 = torch.rand(4, 2, generator=g) * 30, torch.rand(4, 2, generator=g) * 30
    width, color = torch.rand(4, generator=g) * 8 + 1, torch.rand(4, 3, generator=g)
    batch = render_strokes(canvas, p0, p1, width, color)
    for i in range(4):
        single = render_strokes(
            canvas[i : i + 1], p0[i : i + 1], p1[i : i + 1], width[i : i + 1], color[i : i + 1]
        )
        assert torch.allclose(batch[i], single[0])
    # A window with an origin paints what the full canvas gets at those pixels.
    full = render_strokes(canvas[:1], p0[:1], p1[:1], width[:1], color[:1])
    window = render_strokes(
        canvas[:1, :, 5:20, 7:25].clone(), p0[:1], p1[:1], width[:1], color[:1], origin=torch.tensor([[5, 7]])
    )
    assert torch.allclose(window, full[:, :, 5:20, 7:25], atol=1e-6)


def test_draw_strokes_large_canvas_touches_only_bounding_boxes(monkeypatch):
    g = torch.Generator().manual_seed(2)
    n, h, w = 40, 1000, 800
    p0 = torch.rand(n, 2, generator=g) * torch.tensor([h, w])
    p1 = (p0 + torch.randn(n, 2, generator=g) * 15).clamp(min=-5)
    width = torch.rand(n, generator=g) * 10 + 1
    color = torch.rand(n, 3, generator=g)
    boxes = stroke_box(p0, p1, width, h, w)
    seen = []
    original = render.render_strokes

    def spy(canvas, *args, **kwargs):
        seen.append(tuple(canvas.shape[-2:]))
        return original(canvas, *args, **kwargs)

    monkeypatch.setattr(render, "render_strokes", spy)
    canvas = torch.ones(3, h, w)
    out = draw_strokes(canvas, p0, p1, width, color)
    assert out is canvas
    assert len(seen) == n
    box_sizes = [(int(r1 - r0), int(c1 - c0)) for r0, c0, r1, c1 in boxes.tolist()]
    assert seen == box_sizes
    assert max(a * b for a, b in seen) < 0.01 * h * w
    # Pixels outside every box are untouched.
    inside = torch.zeros(h, w, dtype=torch.bool)
    for r0, c0, r1, c1 in boxes.tolist():
        inside[r0:r1, c0:c1] = True
    assert (out[:, ~inside] == 1.0).all()
    assert (out[:, inside] < 1.0).any()


def test_draw_strokes_equals_sequential_full_canvas_rendering():
    g = torch.Generator().manual_seed(3)
    n, h, w = 25, 90, 120
    p0 = torch.rand(n, 2, generator=g) * torch.tensor([h, w])
    p1 = torch.rand(n, 2, generator=g) * torch.tensor([h, w])
    width = torch.rand(n, generator=g) * 9 + 1
    color = torch.rand(n, 3, generator=g)
    alpha = torch.rand(n, generator=g) * 0.5 + 0.5
    expected = torch.full((1, 3, h, w), 0.5)
    for i in range(n):
        s = slice(i, i + 1)
        expected = render_strokes(expected, p0[s], p1[s], width[s], color[s], alpha[s])
    got = draw_strokes(torch.full((3, h, w), 0.5), p0, p1, width, color, alpha)
    assert torch.allclose(got, expected[0], atol=1e-6)
    # Strokes entirely outside the canvas and an empty list are no-ops.
    canvas = torch.full((3, h, w), 0.5)
    outside = torch.tensor([[-50.0, -50.0]])
    draw_strokes(canvas, outside, outside, torch.tensor([4.0]), torch.zeros(1, 3))
    draw_strokes(canvas, torch.zeros(0, 2), torch.zeros(0, 2), torch.zeros(0), torch.zeros(0, 3))
    assert (canvas == 0.5).all()


def test_coverage_sums_are_the_closed_forms_pixel_sums_and_its_loss_change_is_exact():
    from paint_rl.render.geometry import composite, coverage_sums, pixel_terms

    gen = torch.Generator().manual_seed(0)
    n, k, h, w = 3, 5, 7, 6
    x, t = torch.rand((n, 3, h, w), generator=gen), torch.rand((n, 3, h, w), generator=gen)
    a = torch.rand((n, k, h * w), generator=gen).sub_(0.4).clamp_(0.0, 1.0)
    first, second = pixel_terms(x, t)
    assert first.shape == (n, 6, h * w) and second.shape == (n, 7, h * w)
    p, q = coverage_sums(a, (first, second))
    xs, d = x.flatten(2).double(), (x - t).flatten(2).double()
    ad = a.double()
    want_p = torch.cat([torch.einsum("nkp,ncp->nkc", ad, d), torch.einsum("nkp,ncp->nkc", ad, d * xs)], -1)
    terms = torch.cat([torch.ones_like(xs[:, :1]), xs, xs * xs], 1)
    want_q = torch.einsum("nkp,ncp->nkc", ad * ad, terms)
    torch.testing.assert_close(p.double(), want_p, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(q.double(), want_q, rtol=1e-5, atol=1e-5)
    # the loss change the sums give is the one painting the stroke gives
    colour = torch.rand((n, k, 3), generator=gen)
    delta = (
        2 * colour * p[..., :3]
        - 2 * p[..., 3:]
        + colour**2 * q[..., :1]
        - 2 * colour * q[..., 1:4]
        + q[..., 4:]
    ).sum(-1)
    for i in range(k):
        painted = composite(x, a[:, i].view(n, h, w), colour[:, i], 1.0)
        exact = (painted - t).square().sum((1, 2, 3)) - (x - t).square().sum((1, 2, 3))
        torch.testing.assert_close(delta[:, i], exact, rtol=1e-4, atol=1e-4)
