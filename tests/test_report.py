# ruff: noqa: F811  (the fixtures imported from test_train are redefined as arguments)
"""``paint-rl table2`` on two tiny runs: one row per scheme, baselines, paper numbers, JSON, plot."""

from __future__ import annotations

import json

import pytest

from paint_rl.cli import main
from paint_rl.eval.table2 import label_of, scheme_of
from paint_rl.train.run import run
from tests.test_schemes import SSL_TINY
from tests.test_search_bc import SEARCH_TINY
from tests.test_train import image_dir, make_cfg  # noqa: F401


def test_table2_report_from_runs(tmp_path, make_cfg, image_dir, monkeypatch):
    sweep = tmp_path / "sweep"
    run(make_cfg(sweep / "a", "algo=ppo"))
    run(make_cfg(sweep / "b", "algo=ssl", "algo.rounds=1", *SSL_TINY))
    run(make_cfg(sweep / "c", *SEARCH_TINY, "model=spatial", "algo.total_frames=128"))
    out = tmp_path / "table2.md"
    plot = tmp_path / "fig3.png"
    code = main(
        [
            "table2",
            str(sweep),
            "--n",
            "4",
            "--greedy-k",
            "4",
            "--images",
            str(image_dir),
            "--out",
            str(out),
            "--plot",
            str(plot),
            "--proposals",
            "1,3",
        ]
    )
    assert code == 0
    table = out.read_text()
    assert "| RL only (PPO) | 1 |" in table and "| SSL only | 1 |" in table
    assert "| Search-improved cloning, spatial mixture actor | 1 |" in table
    assert "| K=3: B1 | K=3: B2 |" in table
    assert "random policy (baseline)" in table and "greedy search (K=4) (baseline)" in table
    assert "4.67" in table and "30.79" in table  # the paper's numbers beside
    data = json.loads(out.with_suffix(".json").read_text())
    assert {r["scheme"] for r in data["runs"]} == {"ppo", "ssl", "search/spatial"}
    assert data["proposals"] == [1, 3]
    for r in data["runs"]:
        assert r["by_k"]["1"] == r["scores"] and set(r["by_k"]) == {"1", "3"}
    greedy = data["baselines"]["greedy search (K=4)"]
    assert greedy["benchmark2/score"] > data["baselines"]["random policy"]["benchmark2/score"]
    assert plot.stat().st_size > 0

    # Ctrl-C during the second run: the table of the first is written, exit 130
    import paint_rl.cli.table2 as table2_cli

    real, calls = table2_cli._score_run, []

    def interrupted_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(table2_cli, "_score_run", interrupted_second)
    cut = tmp_path / "cut.md"
    argv = ["table2", str(sweep), "--n", "4", "--images", str(image_dir), "--out", str(cut)]
    assert main(argv) == 130
    assert "Interrupted (Ctrl-C) after 1 of 3 runs." in cut.read_text()
    data = json.loads(cut.with_suffix(".json").read_text())
    assert data["interrupted"] is True and len(data["runs"]) == 1 and data["baselines"] == {}


def test_table2_without_runs_is_a_clear_error(tmp_path):
    assert main(["table2", str(tmp_path)]) == 2
    with pytest.raises(ValueError, match="no training run"):
        from paint_rl.eval.table2 import find_runs

        find_runs([tmp_path])


def test_schemes_are_told_apart_by_ssl_rounds_and_actor(tmp_path, make_cfg):
    assert scheme_of(make_cfg(tmp_path, "algo=ppo_ssl")) == "ppo_ssl"
    assert scheme_of(make_cfg(tmp_path, "algo=search")) == "search"
    assert (
        scheme_of(make_cfg(tmp_path, "algo=search", "algo.ssl_first=1", "model=spatial"))
        == "ssl_search/spatial"
    )
    assert (
        label_of("ssl_search/spatial") == "Search-improved cloning after one SSL round, spatial mixture actor"
    )
    assert label_of("ppo") == "RL only (PPO)"
