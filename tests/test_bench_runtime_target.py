"""bench/runtime_target.py: the policy painted is the one ``--checkpoint`` names."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
from runtime_target import painters  # noqa: E402


def test_the_policy_painter_loads_the_named_checkpoint(tmp_path):
    agent = painters()["policy"](0)  # the bundled policy
    assert agent.proposals >= 1
    with pytest.raises((FileNotFoundError, ValueError), match="nothing"):
        painters(checkpoint=str(tmp_path / "nothing.pt"))["policy"](0)
