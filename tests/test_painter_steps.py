"""bench/painter_steps.py: the step clock counts every batch step of the painter; the per-scale sums."""

from __future__ import annotations

import pytest
import torch

from bench.painter_steps import StepClock, clocked_painter, per_scale
from paint_rl.painter.agents import GreedyAgent
from paint_rl.painter.painter import PainterConfig


class Counting:
    """An agent that counts its calls and the windows it was given."""

    def __init__(self, agent):
        self.agent, self.name = agent, agent.name
        self.calls, self.windows = 0, 0

    def __getattr__(self, key):
        return getattr(self.agent, key)

    def act(self, windows, decoder):
        self.calls += 1
        self.windows += int(windows.batch_size[0])
        return self.agent.act(windows, decoder)


def test_the_clock_records_every_step_of_every_scale():
    target = torch.rand((3, 96, 96), generator=torch.Generator().manual_seed(0))
    counting = Counting(GreedyAgent(k=8, seed=0))
    clock = StepClock(counting)
    result = clocked_painter()(clock, PainterConfig(), seed=0).paint(target, 60)
    assert counting.calls > 0
    assert len(clock.steps) == counting.calls
    assert sum(n for _, n, _, _ in clock.steps) == counting.windows
    assert {s for s, _, _, _ in clock.steps} == set(PainterConfig().scales_for(96, 96))
    assert all(t > 0 and 0 <= kept <= n for _, n, t, kept in clock.steps)
    assert sum(t for _, _, t, _ in clock.steps) <= result.seconds
    assert len(result.strokes) == 60
    # every painted stroke was kept by the agent (the last step may be cut short by the budget)
    assert sum(kept for *_, kept in clock.steps) >= 60


def test_per_scale_sums_and_means_coarse_to_fine():
    steps = [(2, n, 0.001 * n, n) for n in (1, 2, 3, 6)]
    steps += [(1, n, 0.002 + 0.001 * n, n // 2) for n in (4, 8)]
    out = per_scale(steps)
    assert list(out) == [2, 1]  # coarse to fine
    assert out[2]["steps"] == 4 and out[2]["windows_per_step"] == pytest.approx(3.0)
    assert out[2]["seconds"] == pytest.approx(0.012) and out[2]["step_ms"] == pytest.approx(3.0)
    assert out[2]["window_ms"] == pytest.approx(1.0) and out[2]["kept_share"] == 1.0
    assert out[1]["seconds"] == pytest.approx(0.016) and out[1]["step_ms"] == pytest.approx(8.0)
    assert out[1]["window_ms"] == pytest.approx(16 / 12) and out[1]["kept_share"] == 0.5
