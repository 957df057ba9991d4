"""bench/coarse_top.py: a short run paints a low budget under both scale lists, a higher one once."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
import coarse_top as bench  # noqa: E402


def test_a_short_run_paints_both_lists_only_where_they_differ(tmp_path, monkeypatch, capsys):
    out = tmp_path / "top.json"
    argv = ["coarse_top.py", "--images", "astronaut", "--sizes", "200", "--strokes", "20,200"]
    monkeypatch.setattr(sys, "argv", [*argv, "--agents", "random", "--out", str(out)])
    bench.main()
    report = json.loads(out.read_text())
    low = {r["scales"]: r for r in report["rows"] if r["strokes"] == 20}
    assert low["before"]["scale_list"] == [2, 1] and low["default"]["scale_list"] == [4, 2, 1]
    assert low["before"]["psnr"] != low["default"]["psnr"]  # the scales changed the painting
    high = [r for r in report["rows"] if r["strokes"] == 200]
    assert [r["scales"] for r in high] == ["before"]  # the same list: painted once
    table = {t["strokes"]: t for t in report["table"]}
    assert table[20]["changed"] and not table[200]["changed"]
    assert table[200]["psnr_default"] == table[200]["psnr_before"] == high[0]["psnr"]
    assert table[20]["psnr_default"] == low["default"]["psnr"] and table[20]["images"] == 1
    assert "2,1 > 4,2,1" in capsys.readouterr().out
