"""bench/paint_memory.py: one painting process's own peak memory, and its option parsing."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
from paint_memory import image_of, parse_budgets, parse_list, peak_of  # noqa: E402


def test_a_painting_process_reports_its_own_peak(tmp_path):
    image, w, h = image_of(0.02, tmp_path)
    assert (w, h) == (163, 122) and image.is_file()
    gib, seconds = peak_of(image, 10, "random", tmp_path / "out")
    assert 0.05 < gib < 8 and seconds > 0  # python with torch loaded holds at least 50 MiB
    assert (tmp_path / "out" / "metrics.json").is_file()
    with pytest.raises(SystemExit, match="failed"):
        peak_of(tmp_path / "missing.png", 10, "random", tmp_path / "out2")


def test_sizes_are_positive_numbers_and_budgets_counts():
    assert parse_list("1,4,12") == [1.0, 4.0, 12.0]
    assert parse_budgets("0,20000") == [0, 20000]
    for bad in ("1,x", "0,2", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_list(bad)
    for bad in ("-1", "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_budgets(bad)
