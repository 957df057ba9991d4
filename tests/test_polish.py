import pytest
import torch

from paint_rl.painter.painter import Painter, PainterConfig
from paint_rl.painter.polish import Adam, _coverage, _Plan, _regions, _samples, layers, loss_and_grads, polish
from paint_rl.painter.stroke_search import StrokeSearch
from paint_rl.render.strokes import StrokeList
from tests.conftest import synthetic_images


def _target(size: int = 64, seed: int = 3) -> torch.Tensor:
    image = synthetic_images(1, size=size, seed=seed)[0]
    return torch.from_numpy(image).permute(2, 0, 1).float() / 255


def _strokes(n: int, h: int, w: int, seed: int = 0) -> StrokeList:
    g = torch.Generator().manual_seed(seed)
    p0 = torch.rand(n, 2, generator=g) * torch.tensor([h, w])
    p1 = p0 + (torch.rand(n, 2, generator=g) - 0.5) * 12
    width = 2 + 6 * torch.rand(n, generator=g)
    color = torch.rand(n, 3, generator=g)
    return StrokeList(p0, p1, width, color, torch.ones(n), torch.ones(n, dtype=torch.int32), h, w)


def test_layers_keep_the_order_of_boxes_that_meet():
    g = torch.Generator().manual_seed(1)
    lo = torch.randint(0, 50, (200, 2), generator=g)
    boxes = torch.cat([lo, lo + torch.randint(1, 12, (200, 2), generator=g)], 1).clamp(max=60)
    layer = layers(boxes, 60, 60)
    meet = ((boxes[:, None, :2] < boxes[None, :, 2:]) & (boxes[None, :, :2] < boxes[:, None, 2:])).all(-1)
    later = torch.arange(200)[:, None] < torch.arange(200)[None]  # i before j
    assert bool((layer[None] > layer[:, None])[meet & later].all())  # j after i wherever they meet
    same = layer[:, None] == layer[None]
    assert not bool((meet & same & ~torch.eye(200, dtype=torch.bool)).any())  # a layer's boxes are disjoint
    assert int(layer.max()) < 199  # and not one stroke per layer


def _soft_render(p0, p1, wd, col, h, w, background):
    """The reference: every stroke in list order over the whole canvas, with autograd."""
    rows = torch.arange(h, dtype=torch.float32).view(1, h, 1)
    cols = torch.arange(w, dtype=torch.float32).view(1, 1, w)
    canvas = background.clone()
    for i in range(p0.shape[0]):
        d = p1[i] - p0[i]
        pr, pc = rows[0] - p0[i, 0], cols[0] - p0[i, 1]
        t = ((pr * d[0] + pc * d[1]) / (d @ d + 1e-6)).clamp(0, 1)
        er, ec = pr - t * d[0], pc - t * d[1]
        dist = (er * er + ec * ec + 1e-6).sqrt()
        a = (wd[i] / 2 + 0.5 - dist).clamp(0, 1)
        canvas = canvas + a * (col[i][:, None, None] - canvas)
    return canvas


def test_hand_written_gradients_match_autograd():
    h = w = 40
    strokes = _strokes(12, h, w)
    target = _target(40)
    background = torch.full((3, h, w), 1.0)
    # regions as wide as the whole canvas, so that the reference (no regions) is the same function
    boxes = _regions(strokes.p0, strokes.p1, strokes.width, h, w, pad=h)
    loss, grads = loss_and_grads(
        strokes.p0, strokes.p1, strokes.width, strokes.color, _Plan(boxes, h, w), background, target
    )
    leaves = [t.clone().requires_grad_() for t in (strokes.p0, strokes.p1, strokes.width, strokes.color)]
    ref = (_soft_render(*leaves, h, w, background) - target).square().mean()
    ref.backward()
    assert loss == pytest.approx(float(ref.detach()), rel=1e-5)
    for ours, leaf in zip(grads, leaves, strict=True):
        torch.testing.assert_close(ours, leaf.grad, rtol=1e-3, atol=1e-7)


def _mixed_strokes(n: int, h: int, w: int, seed: int = 4):
    """Short and long strokes, across and down, some reaching past the image's edges."""
    g = torch.Generator().manual_seed(seed)
    p0 = torch.rand(n, 2, generator=g) * torch.tensor([h, w])
    p1 = p0 + (torch.rand(n, 2, generator=g) - 0.5) * torch.tensor([4.0, 30.0])  # mostly across
    p1[::3] = p0[::3] + (torch.rand(len(range(0, n, 3)), 2, generator=g) - 0.5) * torch.tensor(
        [30.0, 4.0]
    )  # some down
    width = 1.5 + 4 * torch.rand(n, generator=g)
    return p0, p1, width, torch.rand(n, 3, generator=g)


def test_layers_of_many_strokes_give_autograds_gradients():
    h, w = 48, 56
    p0, p1, width, color = _mixed_strokes(60, h, w)
    target = _target(64)[:, :h, :w].contiguous()
    background = torch.full((3, h, w), 0.8)
    boxes = _regions(p0, p1, width, h, w, pad=6)  # regions hold each stroke's whole reach
    plan = _Plan(boxes, h, w)
    assert int(plan.starts.diff().max()) > 1  # layers of several strokes, painted together
    loss, grads = loss_and_grads(p0, p1, width, color, plan, background, target)
    leaves = [t.clone().requires_grad_() for t in (p0, p1, width, color)]
    ref = (_soft_render(*leaves, h, w, background) - target).square().mean()
    ref.backward()
    assert loss == pytest.approx(float(ref.detach()), rel=1e-5)
    for ours, leaf in zip(grads, leaves, strict=True):
        torch.testing.assert_close(ours, leaf.grad, rtol=1e-3, atol=1e-7)


def test_samples_hold_every_covered_pixel_of_a_region_and_a_layer_each_pixel_once():
    h, w = 48, 56
    p0, p1, width, _ = _mixed_strokes(80, h, w, seed=7)
    plan = _Plan(_regions(p0, p1, width, h, w, pad=6), h, w)
    # the strokes moved and widened within their regions, as the polish moves them
    g = torch.Generator().manual_seed(8)
    p0 = p0 + (torch.rand(p0.shape, generator=g) - 0.5) * 4
    p1 = p1 + (torch.rand(p1.shape, generator=g) - 0.5) * 4
    width = width + 3 * torch.rand(width.shape, generator=g)
    a, b, wd = (v.index_select(0, plan.order) for v in (p0, p1, width))
    stroke, rows, cols, pixel, counts, bounds = _samples(plan, a, b, wd)
    cov = _coverage(a, b, wd, stroke, rows, cols)[0]
    taken = set(zip(stroke.tolist(), pixel.tolist(), strict=True))
    assert len(taken) == stroke.numel() and float(cov.sum()) > 0  # no sample twice
    assert torch.equal(counts, torch.bincount(stroke, minlength=a.shape[0])) and bool(
        (stroke.diff() >= 0).all()
    )
    box = plan.boxes.index_select(0, stroke)
    assert bool(((rows >= box[:, 0]) & (rows < box[:, 2]) & (cols >= box[:, 1]) & (cols < box[:, 3])).all())
    # every pixel of a region that the brush covers is a sample (the coverage over the whole region)
    for i, (r0, c0, r1, c1) in enumerate(plan.boxes.tolist()):
        rows_i = torch.arange(r0, r1).repeat_interleave(c1 - c0).float()
        cols_i = torch.arange(c0, c1).repeat(r1 - r0).float()
        dense = _coverage(a, b, wd, torch.full(rows_i.shape, i), rows_i, cols_i)[0]
        covered = (rows_i * w + cols_i).long()[dense > 0].tolist()
        assert covered and all((i, px) in taken for px in covered)
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):  # a layer touches a pixel once
        assert pixel[lo:hi].unique().numel() == hi - lo


def test_polish_lowers_the_loss_and_its_image_is_the_replay():
    target = _target(64)
    painted = Painter(StrokeSearch(), PainterConfig(polish=0)).paint(target, 150)
    out = polish(painted.strokes, target, steps=25, fixed=0)
    assert out.used
    assert out.loss_before == pytest.approx(float((painted.image - target).square().mean()), rel=1e-6)
    assert out.loss_after < 0.97 * out.loss_before
    assert len(out.strokes) == len(painted.strokes)
    assert torch.equal(out.strokes.render(), out.image)  # what the stroke list replays
    assert out.loss_after == pytest.approx(float((out.image - target).square().mean()), rel=1e-6)
    assert out.history[-1] < out.history[0]
    # the first strokes can be kept as they are
    kept = polish(painted.strokes, target, steps=5, fixed=40)
    assert torch.equal(kept.strokes.p0[:40], painted.strokes.p0[:40])
    assert not torch.equal(kept.strokes.p0[40:], painted.strokes.p0[40:])


def test_painter_polish_keeps_the_replay_exact():
    target = _target(64, seed=5)
    plain = Painter(StrokeSearch(), PainterConfig(polish=0)).paint(target, 120)
    polished = Painter(StrokeSearch(), PainterConfig(polish=20)).paint(target, 120)
    default = Painter(StrokeSearch()).paint(target, 120)  # up to 2000 strokes: polished by default
    assert default.loss < plain.loss
    assert polished.loss < plain.loss
    assert torch.equal(polished.strokes.render(), polished.image)
    assert polished.history[-1]["loss"] == pytest.approx(polished.loss)


def test_polish_refuses_what_it_cannot_refine():
    target = _target(32)
    strokes = _strokes(5, 32, 32)
    with pytest.raises(ValueError, match="round brush"):
        polish(
            StrokeList(*(getattr(strokes, k) for k in StrokeList._tensor_fields()), 32, 32, "soft"), target
        )
    with pytest.raises(ValueError, match="opaque"):
        translucent = StrokeList(*(getattr(strokes, k).clone() for k in StrokeList._tensor_fields()), 32, 32)
        translucent.alpha[:] = 0.5
        polish(translucent, target)
    with pytest.raises(ValueError, match="target"):
        polish(strokes, target[:, :16])
    with pytest.raises(ValueError, match="polish"):
        Painter(StrokeSearch(), PainterConfig(polish=-1)).paint(_target(64), 10)
    none = polish(strokes, target, steps=0)
    assert not none.used and none.loss_after == none.loss_before


def test_the_work_budget_lowers_the_steps_or_skips():
    target = _target(64)
    painted = Painter(StrokeSearch(), PainterConfig(polish=0)).paint(target, 100)
    boxes = _regions(painted.strokes.p0, painted.strokes.p1, painted.strokes.width, 64, 64, pad=6)
    pixels = float((boxes[:, 2:] - boxes[:, :2]).prod(1).sum())
    some = polish(painted.strokes, target, steps=60, fixed=0, work=12.5 * pixels)
    assert some.steps == 12 and some.used
    none = polish(painted.strokes, target, steps=60, fixed=0, work=5 * pixels)  # under min_steps
    assert none.steps == 0 and not none.used
    assert torch.equal(none.strokes.p0, painted.strokes.p0)


def test_adam_is_torchs_adam():
    g = torch.Generator().manual_seed(0)
    ours = [torch.rand(5, 2, generator=g), torch.rand(5, generator=g)]
    theirs = [p.clone().requires_grad_() for p in ours]
    opt_ours = Adam([(ours[0], 0.3), (ours[1], 0.01)])
    opt_theirs = torch.optim.Adam([{"params": [theirs[0]], "lr": 0.3}, {"params": [theirs[1]], "lr": 0.01}])
    for _ in range(20):
        grads = [torch.randn(p.shape, generator=g) for p in ours]
        opt_ours.step(grads)
        for p, gr in zip(theirs, grads, strict=True):
            p.grad = gr.clone()
        opt_theirs.step()
    for a, b in zip(ours, theirs, strict=True):
        torch.testing.assert_close(a, b.detach(), rtol=1e-6, atol=1e-7)
