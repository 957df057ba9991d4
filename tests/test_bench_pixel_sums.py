"""bench/pixel_sums.py: both layouts give the project's scorers the same sums, and the swap is undone."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

import paint_rl.envs.greedy as greedy_module
import paint_rl.painter.stroke_search as search_module

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
import pixel_sums as bench  # noqa: E402

from tests.test_train import image_dir  # noqa: E402, F401  (a fixture)


def test_the_baseline_layout_gives_the_same_sums():
    gen = torch.Generator().manual_seed(1)
    x, t = torch.rand((4, 3, 9, 9), generator=gen), torch.rand((4, 3, 9, 9), generator=gen)
    a = torch.rand((4, 6, 81), generator=gen)
    (terms, sums), (old_terms, old_sums) = bench.LAYOUTS["pixels last"], bench.LAYOUTS["pixels first"]
    for new, old in zip(sums(a, terms(x, t)), old_sums(a, old_terms(x, t)), strict=True):
        torch.testing.assert_close(new, old, rtol=1e-5, atol=1e-5)


def test_layout_swaps_the_scorers_sums_and_restores_them_even_on_error():
    before = [(m.pixel_terms, m.coverage_sums) for m in (greedy_module, search_module)]
    with pytest.raises(RuntimeError, match="inside"), bench.layout("pixels first"):
        assert greedy_module.pixel_terms is bench.pixels_first_terms
        assert search_module.coverage_sums is bench.pixels_first_sums
        raise RuntimeError("inside")
    assert [(m.pixel_terms, m.coverage_sums) for m in (greedy_module, search_module)] == before


def test_time_ops_and_a_short_paint_report_both_layouts(monkeypatch):
    monkeypatch.setattr(bench, "SHAPES", (("tiny", 2, 3, 25),))
    (row,) = bench.time_ops(reps=2, iters=1)
    assert row["pixels_first_ms"] > 0 and row["pixels_last_ms"] > 0 and row["relative_difference"] < 1e-5
    rows = bench.time_paint(["greedy-window"], (64, 64), 20)
    assert {(r["image"], r["layout"]) for r in rows} == {
        (i, name) for i in ("astronaut", "coffee", "rocket") for name in bench.LAYOUTS
    }
    assert all(r["strokes"] <= 20 and r["seconds"] > 0 for r in rows)
    (summary,) = bench.summarise_paint(rows, ["greedy-window"])
    assert summary["speedup"] > 0 and summary["pixels last/psnr"] > 0


def test_a_short_search_run_reports_both_layouts_from_the_same_start(tmp_path, image_dir):  # noqa: F811
    small = (
        f"env.references={image_dir}",
        "env.num_envs=4",
        "env.n_patches=64",
        "collector.frames_per_batch=8",
        "algo.search_updates=1",
        "algo.search_batch_size=4",
    )
    rows = bench.time_train(2, 2, str(tmp_path / "runs"), small)
    assert [(r["round"], r["layout"], r["iteration"]) for r in rows] == [
        (r, name, i)
        for r, order in ((0, list(bench.LAYOUTS)), (1, list(reversed(bench.LAYOUTS))))
        for name in order
        for i in range(2)
    ]
    assert all(r["collect_s"] > 0 and r["update_s"] > 0 for r in rows)
    # the same layout from the same start takes the same first update, round after round
    first = {(r["round"], r["layout"]): r["bc_loss"] for r in rows if r["iteration"] == 0}
    for name in bench.LAYOUTS:
        assert first[(0, name)] == first[(1, name)]
    summary = bench.summarise_train(rows)
    assert summary["collect_speedup"] > 0 and set(summary["first_bc_loss"]) == set(bench.LAYOUTS)
