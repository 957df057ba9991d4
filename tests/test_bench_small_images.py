"""bench/small_images.py: images resized to the asked short side, and a short run paints each case
under both scale lists and summarises them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
import small_images as bench  # noqa: E402


def test_resized_keeps_the_aspect_at_the_short_side():
    image = np.zeros((300, 451, 3), np.uint8)
    assert bench.resized(image, 100).shape == (100, 150, 3)
    assert bench.resized(image.transpose(1, 0, 2), 64).shape == (96, 64, 3)


def test_a_short_run_paints_both_scale_lists(tmp_path, monkeypatch, capsys):
    out = tmp_path / "small.json"
    argv = ["small_images.py", "--images", "astronaut", "--shorts", "64", "--strokes", "40"]
    monkeypatch.setattr(sys, "argv", [*argv, "--agents", "random", "--out", str(out)])
    bench.main()
    report = json.loads(out.read_text())
    rows = {r["scales"]: r for r in report["rows"]}
    assert rows["1"]["scale_list"] == [1] and rows["default"]["scale_list"] == [2, 1]
    assert all(r["short"] == 64 and r["agent"] == "random" and r["psnr"] > 0 for r in rows.values())
    (case,) = report["table"]
    assert case["images"] == 1 and case["default_wins"] == int(rows["default"]["psnr"] > rows["1"]["psnr"])
    assert case["psnr_1"] == rows["1"]["psnr"] and case["psnr_default"] == rows["default"]["psnr"]
    assert "random" in capsys.readouterr().out
