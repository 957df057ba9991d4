"""The two policies shipped in the package, and the names the commands accept for them."""

from __future__ import annotations

import json

import pytest
import torch

from paint_rl.cli import main
from paint_rl.train.checkpoint import (
    BUNDLED_POLICY,
    DETERMINISTIC_POLICY,
    POLICY_NAMES,
    find_checkpoint,
    load_policy,
)


def test_the_names_resolve_to_the_shipped_files_unless_a_path_of_that_name_exists(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert find_checkpoint("bundled") == BUNDLED_POLICY
    assert find_checkpoint("deterministic") == DETERMINISTIC_POLICY
    assert set(POLICY_NAMES) == {"bundled", "deterministic"}
    # a run folder called "bundled" in the working directory is what the user means
    (tmp_path / "bundled" / "checkpoints").mkdir(parents=True)
    (tmp_path / "bundled" / "checkpoints" / "last.pt").write_bytes(b"")
    assert find_checkpoint("bundled").resolve() == tmp_path / "bundled" / "checkpoints" / "last.pt"
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        find_checkpoint("determinstic")  # a misspelt name is an ordinary missing path


def test_a_missing_shipped_file_is_named_as_missing_from_the_install(tmp_path, monkeypatch):
    from paint_rl.train import checkpoint as ckpt

    monkeypatch.setitem(ckpt.POLICY_NAMES, "deterministic", tmp_path / "gone.pt")
    with pytest.raises(FileNotFoundError, match="gone.pt: this shipped policy is missing"):
        find_checkpoint("deterministic")


def test_the_deterministic_policy_is_the_mixture_with_its_selection_head():
    actor, critic, cfg = load_policy("deterministic")
    assert cfg.model.name == "spatial" and int(cfg.model.pick) > 0
    # its deterministic action is finite and in the action box, as the painter decodes it
    obs = torch.rand((4, 12, 41, 41), generator=torch.Generator().manual_seed(0))
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        action = actor(TensorDict({"observation": obs}, batch_size=[4]))["action"]
    assert action.shape == (4, 6) and bool(((action >= 0) & (action <= 1)).all())


def test_at_one_proposal_the_deterministic_policy_scores_above_the_bundled_one(tmp_path):
    """On the held-out benchmark patches (a small seeded set), deterministic actions: the shipped
    deterministic policy is the better one on both benchmarks (on the full sets 75.72 / 94.27
    against 70.53 / 92.56, docs/search.md)."""
    scores = {}
    for name in ("deterministic", "bundled"):
        out = tmp_path / f"{name}.json"
        assert main(["evaluate", name, "--n", "32", "--max-steps", "20", "--out", str(out)]) == 0
        report = json.loads(out.read_text())
        assert report["checkpoint"] == name
        scores[name] = report["policy"]
    for bench in ("benchmark1", "benchmark2"):
        assert scores["deterministic"][f"{bench}/score"] > scores["bundled"][f"{bench}/score"], scores


def test_evaluate_takes_its_thread_count_and_reports_it(tmp_path):
    before = torch.get_num_threads()
    try:
        out = tmp_path / "e.json"
        argv = ["evaluate", "bundled", "--n", "2", "--max-steps", "2", "--threads", "1", "--out", str(out)]
        assert main(argv) == 0
        assert json.loads(out.read_text())["threads"] == 1 == torch.get_num_threads()
    finally:
        torch.set_num_threads(before)
