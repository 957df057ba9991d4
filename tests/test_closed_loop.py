"""make_medium and the closed-loop greedy painter on the tensor medium (no MyPaint needed)."""

from __future__ import annotations

import pytest
import torch

from paint_rl.envs.sim import l2_loss
from paint_rl.painter.closed_loop import greedy_paint
from paint_rl.render.brushes import BRUSHES
from paint_rl.render.media import TensorMedium, make_medium
from paint_rl.render.raster import draw_strokes
from tests.conftest import synthetic_images


@pytest.fixture
def one_thread():
    """Tiny tensors: with several threads on a loaded machine, thread hand-offs dominate the run time."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _target(size: int = 48) -> torch.Tensor:
    return torch.from_numpy(synthetic_images(1, size, seed=1)[0]).permute(2, 0, 1).float() / 255


@pytest.mark.parametrize("name", sorted(BRUSHES))
def test_tensor_medium_draws_like_draw_strokes(name):
    g = torch.Generator().manual_seed(0)
    p0 = torch.rand(6, 2, generator=g) * 40
    p1 = torch.rand(6, 2, generator=g) * 40
    width, color, alpha = (
        2 + torch.rand(6, generator=g) * 8,
        torch.rand(6, 3, generator=g),
        torch.rand(6, generator=g),
    )
    medium = TensorMedium(40, 50, brush=name)
    medium.draw(p0, p1, width, color, alpha)
    expected = draw_strokes(torch.ones(3, 40, 50), p0, p1, width, color, alpha, brush=name)
    assert torch.equal(medium.image(), expected)
    assert torch.equal(medium.read(5, 7, 20, 30), expected[:, 5:20, 7:30])
    assert medium.read(-3, -3, 100, 100).shape == (3, 40, 50)


def test_make_medium_specs():
    assert make_medium("soft", 8, 9).brush.name == "soft"
    assert make_medium("round", 8, 9).image().shape == (3, 8, 9)
    with pytest.raises(ValueError, match="unknown brush 'oil'"):
        make_medium("oil", 8, 8)


@pytest.mark.parametrize("name", sorted(BRUSHES))
def test_greedy_paint_lowers_the_loss(name, one_thread):
    target = _target()
    medium = TensorMedium(48, 48, brush=name)
    losses = greedy_paint(medium, target, 15, candidates=24, seed=0)
    assert len(losses) == 16
    assert losses[0] == pytest.approx(float(l2_loss(torch.ones(1, 3, 48, 48), target[None])))
    # The proxy is the medium's own brush, so a stroke is painted only if it lowers the loss.
    assert all(b <= a + 1e-6 for a, b in zip(losses, losses[1:], strict=False))
    assert losses[-1] < 0.8 * losses[0]


def test_greedy_paint_is_seeded(one_thread):
    a = greedy_paint(TensorMedium(32, 32), _target(32), 5, candidates=8, seed=3)
    b = greedy_paint(TensorMedium(32, 32), _target(32), 5, candidates=8, seed=3)
    assert a == b
    with pytest.raises(ValueError, match="candidates"):
        greedy_paint(TensorMedium(32, 32), _target(32), 5, candidates=0)
