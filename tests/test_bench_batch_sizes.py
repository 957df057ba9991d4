"""bench/batch_sizes.py: its per-scale accounts add up to the painting, and a short run reports both
painters and both tables."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
import batch_sizes as bench  # noqa: E402

from paint_rl.painter.agents import GreedyAgent  # noqa: E402
from paint_rl.painter.painter import PainterConfig  # noqa: E402


def test_the_scales_account_for_every_step_and_stroke_and_the_agent_is_given_back():
    target = bench.load_image("astronaut", resize="140x96")
    assert tuple(target.shape) == (3, 96, 140) and 0 <= float(target.min()) < float(target.max()) <= 1
    agent = GreedyAgent(k=8, seed=0)
    calls = []
    act = agent.act
    agent.act = lambda windows, decoder: (calls.append(windows.batch_size[0]), act(windows, decoder))[1]
    out = bench.paint_by_scale(agent, target, 120, PainterConfig(scales=(2, 1)))
    assert [s["scale"] for s in out["scales"]] == [2, 1]
    assert sum(s["steps"] for s in out["scales"]) == len(calls)  # every act call counted once
    assert sum(s["windows"] for s in out["scales"]) == sum(calls)
    assert sum(s["painted"] for s in out["scales"]) == out["strokes"] == 120
    for s in out["scales"]:
        assert s["windows"] >= s["painted"] > 0 and s["agent"] > 0 and s["own"] > 0
    assert sum(s["agent"] + s["own"] for s in out["scales"]) <= out["seconds"] * 1.05
    assert agent.act.__name__ == "<lambda>"  # the bench's timer is taken off again
    summary = bench.summarise(
        "x", [{"painter": n, **{k: v for k, v in out.items() if k != "image"}} for n in bench.PAINTERS]
    )
    assert [r["scale"] for r in summary] == [2, 1, "all"]
    assert (
        summary[-1]["policy/steps"] == len(calls) and summary[-1]["ratio"] == 1.0
    )  # the same painting twice


def test_a_short_run_writes_both_tables(tmp_path, monkeypatch, capsys):
    out = tmp_path / "bs.json"
    args = [
        "--images",
        "coffee",
        "--resize",
        "90x60",
        "--strokes",
        "40",
        "--crop",
        "48",
        "--crop-strokes",
        "20",
    ]
    args += ["--batches", "1,2", "--reps", "1", "--iters", "1", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", ["batch_sizes.py", *args])
    threads = torch.get_num_threads()
    try:
        assert bench.main() == 0
    finally:
        torch.set_num_threads(threads)  # main runs on one thread, as the bench does
    data = json.loads(out.read_text())
    assert {r["case"] for r in data["summary"]} == {"resize", "crop"}
    assert [r["batch"] for r in data["calls"]] == [1, 2]
    assert all(r["policy_ms"] > 0 and r["greedy-window_ms"] > 0 for r in data["calls"])
    assert {(p["case"], p["painter"]) for p in data["paintings"]} == {
        (c, n) for c in ("resize", "crop") for n in bench.PAINTERS
    }
    printed = capsys.readouterr().out
    assert "| windows B |" in printed and "| case | scale |" in printed
