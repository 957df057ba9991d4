"""The fixed benchmark sets and the deterministic evaluation."""

from __future__ import annotations

import pytest
import torch

from paint_rl.envs.benchmarks import evaluate, make_benchmark, make_validation_sets
from paint_rl.envs.data import ImageSource
from paint_rl.envs.policies import random_policy
from paint_rl.learn.models import make_models
from tests.conftest import synthetic_images


@pytest.fixture(scope="module")
def source():
    images = synthetic_images(2, seed=3)
    return ImageSource(("a", "b"), tuple((lambda a=a: a) for a in images))


def test_benchmarks_are_fixed_by_their_seed(source):
    a = make_benchmark(1, 8, seed=5, source=source)
    b = make_benchmark(1, 8, seed=5, source=source)
    c = make_benchmark(1, 8, seed=6, source=source)
    for key in ("target", "canvas", "position"):
        torch.testing.assert_close(getattr(a, key), getattr(b, key))
    assert not torch.equal(a.target, c.target)
    assert a.target.shape == a.canvas.shape == (8, 3, 41, 41) and a.position.shape == (8, 2)


def test_validation_sets_are_both_kinds_cut_as_the_benchmarks_and_named_val(source):
    sets = make_validation_sets(source, 6, seed=7, patch_size=33)
    assert [s.name for s in sets] == ["val1", "val2"]
    for kind, got in zip((1, 2), sets, strict=True):
        want = make_benchmark(kind, 6, seed=7, source=source, patch_size=33)
        for key in ("target", "canvas", "position"):
            torch.testing.assert_close(getattr(got, key), getattr(want, key))
    assert sets[0].target.shape == (6, 3, 33, 33)


def test_benchmark_starts(source):
    blank = make_benchmark(2, 6, seed=0, source=source)
    assert torch.all(blank.canvas == 1.0)
    other = make_benchmark(1, 6, seed=0, source=source)
    assert not torch.all(other.canvas == 1.0)
    assert not torch.equal(other.canvas, other.target)
    with pytest.raises(ValueError, match="kind must be 1 or 2"):
        make_benchmark(3, 4, source=source)


def test_default_benchmarks_use_the_held_out_images():
    bench = make_benchmark(2, 4, seed=0)
    assert len(bench) == 4


def test_evaluation_is_deterministic_and_reports_each_step_count(source):
    bench = make_benchmark(2, 6, seed=0, source=source)
    actor, _ = make_models((12, 41, 41))
    a = evaluate(actor, bench, max_steps=8, t_min=2, report_steps=(2, 4))
    b = evaluate(actor, bench, max_steps=8, t_min=2, report_steps=(2, 4))
    assert a == b
    assert set(a) == {"score", "length", "score@2", "score@4", "score@8"}
    assert a["score"] == a["score@8"]
    assert 1 <= a["length"] <= 8
    done = []  # progress: each batch's canvases, as they finish
    c = evaluate(actor, bench, max_steps=8, t_min=2, report_steps=(2, 4), batch_size=4, progress=done.append)
    assert done == [4, 2] and c == pytest.approx(a, rel=1e-5)  # batches of 4 sum in another order


def test_random_policy_paints_something_and_critic_ends_episodes(source):
    bench = make_benchmark(2, 16, seed=0, source=source)
    result = evaluate(random_policy(0), bench, max_steps=30, t_min=1, report_steps=(1,), batch_size=5)
    # a random stroke on a blank canvas usually helps and sometimes hurts: the critic cuts episodes short
    assert result["length"] < 30
    assert result["score@1"] != 0.0


def test_scores_accumulate_rewards_up_to_the_end(source):
    """With the critic condition never triggering (t_min = max_steps) the score is the loss reduction."""
    bench = make_benchmark(2, 4, seed=1, source=source)
    result = evaluate(random_policy(1), bench, max_steps=3, t_min=3, report_steps=(1, 2))
    assert result["length"] == 3
    assert result["score@1"] != result["score@2"] or result["score@2"] != result["score"]
