"""bench/free_network.py: the replayed network paints the recorded painting, without the network."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
from free_network import network_tape, paint_three  # noqa: E402


def test_three_paintings_with_the_network_replayed():
    from paint_rl.painter.painter import PainterConfig

    target = torch.rand(3, 96, 96, generator=torch.Generator().manual_seed(0))
    for first in range(3):
        out = paint_three(target, 40, PainterConfig(polish=0), 0, first, None, None)
        assert out["order"].index("policy") < out["order"].index("replayed")
        assert out["order"][0] == ("greedy-window" if first == 2 else "policy")
        assert out["network_calls"] > 0
        # the same painting (checked bit for bit inside), so the same quality
        assert out["replayed"]["psnr"] == out["policy"]["psnr"]
        assert out["replayed"]["strokes"] == out["policy"]["strokes"] > 0
        assert out["ratio_free"] == out["replayed"]["seconds"] / out["greedy-window"]["seconds"]


def test_the_replay_does_not_run_the_network_and_notices_a_divergence():
    from paint_rl.learn import search_bc
    from paint_rl.painter.agents import make_agent

    agent = make_agent("policy", proposals=8, seed=0)
    obs = torch.rand(3, 12, 41, 41, generator=torch.Generator().manual_seed(1))
    tape: list = []
    with network_tape("record", tape):
        recorded = search_bc.actor_params(agent.actor, obs)
    assert len(tape) == 1 and search_bc.actor_params is not None

    class Broken:  # any call into the network would fail
        def __getattr__(self, name):
            raise AssertionError("the network ran")

    with network_tape("replay", tape):
        replayed = search_bc.actor_params(Broken(), obs)
        assert torch.equal(replayed["loc"], recorded["loc"])
        with pytest.raises(StopIteration):
            search_bc.actor_params(Broken(), obs)  # the tape is spent
    with network_tape("replay", tape), pytest.raises(RuntimeError, match="another way"):
        search_bc.actor_params(Broken(), obs[:2])  # another batch than recorded
    # outside the block the real function is back
    assert torch.equal(search_bc.actor_params(agent.actor, obs)["loc"], recorded["loc"])
