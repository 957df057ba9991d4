"""bench/search_margins.py: the search at an older commit paints the same as main's, and its cases parse."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))  # as the benches run: _report
from search_margins import compare, parse_cases  # noqa: E402

from paint_rl.painter.stroke_search import StrokeSearch  # noqa: E402


def test_cases_parse():
    assert parse_cases("1000x800:20000,64x48:10") == [(1000, 800, 20000), (64, 48, 10)]
    for bad in ("1000x800", "ax8:1", "0x8:1", "8x8:0"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_cases(bad)


def test_compare_checks_the_paintings_are_the_same():
    target = torch.rand(3, 60, 80, generator=torch.Generator().manual_seed(0))

    class Same(StrokeSearch):
        pass

    row = compare(Same, target, 120, 2)
    assert row["same"] and row["strokes"] == 120 and row["old_grid_bytes"] == row["new_grid_bytes"]

    class Other(StrokeSearch):
        def __init__(self, seed=0):
            super().__init__(seed=seed + 1)

    with pytest.raises(SystemExit, match="different paintings"):
        compare(Other, target, 120, 1)


@pytest.mark.skipif(
    shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs a git checkout"
)
def test_the_old_search_paints_what_main_paints():
    from outputs_speed import _module_at

    rev = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", "-q", "8e5ecc3"], capture_output=True
    )
    if rev.returncode != 0:
        pytest.skip("a shallow clone without commit 8e5ecc3")
    old = _module_at("8e5ecc3", "paint_rl/painter/stroke_search.py", "old_stroke_search_test")

    class OldSearch(old.StrokeSearch, StrokeSearch):
        pass

    target = torch.rand(3, 90, 120, generator=torch.Generator().manual_seed(1))
    row = compare(OldSearch, target, 300, 1)
    assert row["same"] and row["new_grid_bytes"] < row["old_grid_bytes"]
