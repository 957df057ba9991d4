"""bench/scale_power.py: a short run paints each budget under each power and summarises them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
import scale_power as bench  # noqa: E402


def test_a_short_run_paints_every_power(tmp_path, monkeypatch, capsys):
    out = tmp_path / "power.json"
    argv = ["scale_power.py", "--images", "astronaut", "--crop", "96", "--strokes", "30", "--powers", "0,2"]
    monkeypatch.setattr(sys, "argv", [*argv, "--agents", "random", "--out", str(out)])
    bench.main()
    report = json.loads(out.read_text())
    rows = {r["power"]: r for r in report["rows"]}
    assert set(rows) == {0.0, 2.0} and all(r["scale_list"] == [2, 1] and r["psnr"] > 0 for r in rows.values())
    assert rows[0.0]["psnr"] != rows[2.0]["psnr"]  # the split changed the painting
    table = {t["power"]: t for t in report["table"]}
    assert all(table[p]["psnr"] == rows[p]["psnr"] and table[p]["images"] == 1 for p in rows)
    assert "random" in capsys.readouterr().out


def test_an_explicit_scale_list_is_painted(tmp_path, monkeypatch):
    out = tmp_path / "power.json"
    argv = ["scale_power.py", "--images", "astronaut", "--crop", "96", "--strokes", "30", "--powers", "2"]
    monkeypatch.setattr(sys, "argv", [*argv, "--scales", "1", "--agents", "random", "--out", str(out)])
    bench.main()
    report = json.loads(out.read_text())
    assert report["scales"] == [1] and [r["scale_list"] for r in report["rows"]] == [[1]]
