"""bench/polish_speed.py: main's polish against the polish at an older commit, each in a fresh process."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))  # as the benches run: _report
from polish_speed import compare  # noqa: E402


@pytest.mark.skipif(
    shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs a git checkout"
)
def test_the_old_and_new_polish_reach_the_same_loss(tmp_path):
    rev = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", "-q", "0154af9"], capture_output=True
    )
    if rev.returncode != 0:
        pytest.skip("a shallow clone without commit 0154af9")
    target = torch.rand(3, 48, 64, generator=torch.Generator().manual_seed(0))
    row = compare(target, 80, 1, "0154af9", 12, tmp_path)  # at least the 10 steps it skips below
    assert row["strokes"] == 80 and row["old_steps"] == row["new_steps"] == 12
    assert row["new_loss_after"] < row["loss_before"]
    assert row["new_loss_after"] == pytest.approx(row["old_loss_after"], rel=1e-4)
    assert row["ratio"] > 0 and row["new_peak_gib"] > 0
