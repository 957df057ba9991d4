# ruff: noqa: F811  (the fixtures imported from test_train are redefined as arguments)
"""Algorithm 1 for real: ppo_ssl rounds sliced by wall clock; algo=ssl keeps its best round."""

from __future__ import annotations

import time

import torch

from paint_rl.train import schemes
from paint_rl.train.run import run
from tests.test_schemes import SSL_TINY, _csv_rows
from tests.test_train import image_dir, make_cfg  # noqa: F401  (fixtures)


def test_ppo_ssl_slices_the_wall_clock_over_the_rounds(tmp_path, make_cfg):
    out = tmp_path / "sliced"
    # a frame budget far beyond what 30 s give: without the time slices only round 0 would run
    cfg = make_cfg(
        out, "algo=ppo_ssl", "algo.rounds=3", "algo.total_frames=10000000", "algo.max_minutes=0.5", *SSL_TINY
    )
    t0 = time.monotonic()
    metrics = run(cfg)
    assert time.monotonic() - t0 < 120
    assert [float(r.split(",")[1]) for r in _csv_rows(out, "ssl/round")] == [0.0, 1.0, 2.0]
    assert [float(r.split(",")[1]) for r in _csv_rows(out, "round/index")] == [0.0, 1.0, 2.0]
    assert metrics["iteration"] >= 3  # PPO ran in every round
    assert metrics["frames"] < 10000000


def test_ppo_ssl_without_round_slices_runs_out_in_round_zero(tmp_path, make_cfg):
    out = tmp_path / "unsliced"
    cfg = make_cfg(
        out,
        "algo=ppo_ssl",
        "algo.rounds=3",
        "algo.total_frames=10000000",
        "algo.max_minutes=0.1",
        "algo.round_minutes=false",
        *SSL_TINY,
    )
    run(cfg)
    assert [float(r.split(",")[1]) for r in _csv_rows(out, "ssl/round")] == [0.0]


def test_ssl_keeps_the_round_with_the_best_validation_score(tmp_path, make_cfg, monkeypatch):
    out = tmp_path / "best"
    scores = iter([1.0, 5.0, 2.0])
    kept = {}
    real_sets = schemes.validation_sets

    def fake_validate(r, sets):
        assert all(b.name.startswith("val") for b in sets)
        score = next(scores)
        kept[score] = {k: v.clone() for k, v in r.state.actor.state_dict().items()}
        return score

    sets_seen = []
    monkeypatch.setattr(schemes, "validate", fake_validate)
    monkeypatch.setattr(schemes, "validation_sets", lambda r: sets_seen.append(1) or real_sets(r))
    run(make_cfg(out, "algo=ssl", "algo.rounds=3", "algo.select_best=true", "algo.val_n=4", *SSL_TINY))
    assert sets_seen == [1]
    data = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert data["extra"]["ssl_best_round"] == 1
    for key, value in kept[5.0].items():
        assert torch.equal(data["actor"][key], value)
    assert any(not torch.equal(data["actor"][k], v) for k, v in kept[2.0].items())
    # the final evaluation scores the kept round's actor: it is the last row, after round 2's
    assert len(data["history"]) >= 2 and data["history"][-1]["frames"] == data["history"][-2]["frames"]


def test_validation_sets_come_from_the_training_images(tmp_path, make_cfg, image_dir):
    from paint_rl.train.run import Run

    r = Run(make_cfg(tmp_path / "v", "algo=ssl", "algo.val_n=4", *SSL_TINY))
    sets = schemes.validation_sets(r)
    assert [b.name for b in sets] == ["val1", "val2"] and len(sets[0]) == 4
    # the default (built-in) references: the training split, never the benchmark images
    from paint_rl.envs.data import BUILTIN_HELDOUT, ImageSource

    train = ImageSource.builtin().split()[0]
    assert not set(train.names) & set(BUILTIN_HELDOUT)
    score = schemes.validate(r, sets)
    assert -100.0 <= score <= 100.0
