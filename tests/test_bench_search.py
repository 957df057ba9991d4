"""The search benches' helpers: bench/critic_lookahead.py's correlation, bench/proposal_temperature.py's grid."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from bench.critic_lookahead import within_state_correlation
from bench.proposal_temperature import searches


def test_within_state_correlation_per_row():
    gains = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [1.0, 1.0, 1.0], [0.0, 1.0, 0.0]])
    values = torch.tensor([[2.0, 4.0, 6.0], [3.0, 2.0, 1.0], [5.0, 1.0, 2.0], [1.0, 1.0, 1.0]])
    corr = within_state_correlation(gains, values)
    assert corr.tolist() == pytest.approx([1.0, -1.0, 0.0, 0.0])


def test_within_state_correlation_matches_pearson():
    g = torch.Generator().manual_seed(0)
    gains, values = torch.randn(5, 8, generator=g), torch.randn(5, 8, generator=g)
    corr = within_state_correlation(gains, values)
    for row in range(5):
        expected = torch.corrcoef(torch.stack([gains[row], values[row]]))[0, 1]
        assert float(corr[row]) == pytest.approx(float(expected), abs=1e-6)


def grid(retries="0,3", weights="0"):
    return SimpleNamespace(retries=retries, value_weights=weights)


def test_searches_pairs_retries_with_the_gain_and_weights_without_retries():
    assert searches(grid(), 1, True) == [(0, 0.0)]  # the deterministic policy: nothing to search
    assert searches(grid(), 8, False) == [(0, 0.0), (3, 0.0)]
    assert searches(grid(weights="0,0.1"), 8, True) == [(0, 0.0), (3, 0.0), (0, 0.1)]
    assert searches(grid(weights="0.1,1"), 8, True) == [(0, 0.1), (0, 1.0)]


@pytest.mark.parametrize("weights, critic", [("-1", True), ("0.1", False)])
def test_searches_refuses_bad_weights(weights, critic):
    with pytest.raises(SystemExit):
        searches(grid(weights=weights), 8, critic)
