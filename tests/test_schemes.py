# ruff: noqa: F811  (the fixtures imported from test_train are redefined as arguments)
"""The self-supervised schemes wired into the trainer: algo=ssl, algo=ppo_ssl, algo=bc."""

from __future__ import annotations

import pytest
import torch

from paint_rl.learn.losses import save_pairs
from paint_rl.train.run import run
from tests.test_train import image_dir, make_cfg  # noqa: F401  (fixtures)

SSL_TINY = [
    "algo.ssl_episodes=16",
    "algo.ssl_num_envs=8",
    "algo.ssl_max_steps=5",
    "algo.ssl_epochs=1",
    "algo.ssl_batch_size=16",
]


def _csv_rows(out, name):
    return (out / "logs" / "scalars" / f"{name}.csv").read_text().strip().splitlines()


def test_ssl_only_clones_without_ppo(tmp_path, make_cfg):
    out = tmp_path / "ssl"
    metrics = run(make_cfg(out, "algo=ssl", "algo.rounds=1", *SSL_TINY))
    assert "eval/benchmark2/score" in metrics
    assert metrics["iteration"] == 0  # no PPO iteration
    assert 16 <= metrics["frames"] <= 16 * 5  # the rollout frames of 16 episodes of at most 5 strokes
    assert _csv_rows(out, "train/bc_loss")
    data = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert data["extra"]["ssl_rounds_done"] == 1


def test_ssl_only_rounds_carry_the_actor_and_stop_on_the_budget(tmp_path, make_cfg):
    out = tmp_path / "ssl3"
    metrics = run(make_cfg(out, "algo=ssl", "algo.rounds=3", "algo.eval_every_rounds=2", *SSL_TINY))
    assert metrics["iteration"] == 0
    assert 3 * 16 <= metrics["frames"] <= 3 * 16 * 5  # three rounds of fresh random episodes
    assert [float(r.split(",")[1]) for r in _csv_rows(out, "ssl/round")] == [0.0, 1.0, 2.0]
    # evaluated at the start, after round 2 (every 2 rounds) and after the last round
    assert len(_csv_rows(out, "eval/benchmark2/score")) == 3
    data = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert data["extra"]["ssl_rounds_done"] == 3

    # a spent wall-clock budget stops the loop after the first round
    out = tmp_path / "ssl_budget"
    metrics = run(make_cfg(out, "algo=ssl", "algo.rounds=50", "algo.max_minutes=0.00001", *SSL_TINY))
    data = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert data["extra"]["ssl_rounds_done"] == 1
    assert metrics["frames"] <= 16 * 5


def test_ppo_ssl_runs_every_round_then_ppo(tmp_path, make_cfg):
    out = tmp_path / "combined"
    cfg = make_cfg(out, "algo=ppo_ssl", "algo.rounds=2", "algo.total_frames=256", *SSL_TINY)
    metrics = run(cfg)
    assert metrics["iteration"] >= 2  # PPO ran in both rounds
    assert metrics["frames"] >= 256
    assert [float(r.split(",")[1]) for r in _csv_rows(out, "ssl/round")] == [0.0, 1.0]
    # the second round rolled out the actor (not the random policy), after PPO of round 0
    data = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert data["extra"]["ssl_rounds_done"] == 2


def test_ppo_ssl_resume_skips_done_rounds(tmp_path, make_cfg, monkeypatch):
    out = tmp_path / "resume"
    overrides = ("algo=ppo_ssl", "algo.rounds=2", "algo.total_frames=256", *SSL_TINY)
    calls = []
    from paint_rl.train import schemes

    real = schemes._ssl_once

    def stop_in_round_one(r, k, policy):
        calls.append(k)
        if k == 1:
            raise KeyboardInterrupt  # killed during round 1's rollouts
        return real(r, k, policy)

    monkeypatch.setattr(schemes, "_ssl_once", stop_in_round_one)
    with pytest.raises(KeyboardInterrupt):
        run(make_cfg(out, *overrides))
    monkeypatch.setattr(schemes, "_ssl_once", lambda r, k, policy: calls.append(k) or real(r, k, policy))
    metrics = run(make_cfg(out, *overrides, f"resume={out}"))
    assert calls == [0, 1, 1]  # round 0 not repeated after the resume
    assert metrics["frames"] >= 256


def test_bc_clones_expert_pairs(tmp_path, make_cfg):
    cfg = make_cfg(tmp_path / "bc", "algo=bc", f"algo.pairs={tmp_path / 'pairs.pt'}", *SSL_TINY)
    g = torch.Generator().manual_seed(0)
    obs = torch.rand(64, 12, 41, 41, generator=g)
    act = torch.full((64, 6), 0.25) + 0.05 * torch.rand(64, 6, generator=g)
    save_pairs(tmp_path / "pairs.pt", obs, act)
    metrics = run(cfg)
    assert "eval/benchmark1/score" in metrics
    assert _csv_rows(tmp_path / "bc", "train/bc_loss")


def test_bc_without_pairs_is_a_clear_error(tmp_path, make_cfg):
    with pytest.raises(Exception, match="pairs"):
        run(make_cfg(tmp_path / "bc", "algo=bc"))
