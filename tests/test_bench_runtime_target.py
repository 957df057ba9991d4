"""bench/runtime_target.py: the policy painted is the one ``--checkpoint`` names."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
from runtime_target import paint_pair, painters  # noqa: E402


def test_the_policy_painter_loads_the_named_checkpoint(tmp_path):
    agent = painters()["policy"](0)  # the bundled policy
    assert agent.proposals >= 1
    with pytest.raises((FileNotFoundError, ValueError), match="nothing"):
        painters(checkpoint=str(tmp_path / "nothing.pt"))["policy"](0)
    # a shipped policy by its name, at the proposals asked for
    agent = painters(checkpoint="deterministic", proposals=1)["policy"](0)

    def size(a):
        return sum(p.numel() for p in a.actor.parameters())

    assert agent.proposals == 1 and size(agent) != size(
        painters()["policy"](0)
    )  # the mixture, not the Gaussian


def test_a_pair_can_paint_the_reference_under_its_own_config():
    import dataclasses

    import torch

    from paint_rl.painter.painter import PainterConfig

    config = PainterConfig(polish=0)
    target = torch.rand(3, 96, 96, generator=torch.Generator().manual_seed(0))
    greedy = dataclasses.replace(config, scales=(1,))
    pair = paint_pair(target, 30, config, 0, "greedy-window", greedy_config=greedy)
    assert pair["greedy-window"]["scales"] == [1] and pair["policy"]["scales"] == [2, 1]
    assert pair["first"] == "greedy-window" and pair["policy"]["strokes"] <= 30
    assert pair["ratio"] == pair["policy"]["seconds"] / pair["greedy-window"]["seconds"]
