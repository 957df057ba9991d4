"""bench/time_to_score.py: the training clock's bookkeeping, the time ratio, and the SB3 policy wrapper."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bench.time_to_score import ScoreClock, compose_config, gym_env_kwargs, score_patches, time_ratio
from tests.extras import needs


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def scripted(clock: FakeClock, scores, eval_cost: float):
    """An evaluation that returns the next score and takes ``eval_cost`` seconds of the fake clock."""
    it = iter(scores)

    def evaluate():
        clock.t += eval_cost
        return {"score": next(it)}

    return evaluate


def train(score_clock: ScoreClock, clock: FakeClock, step: float, frames: int = 2048, limit: int = 100):
    score_clock.start()
    for i in range(1, limit):
        clock.t += step
        if score_clock.tick(i * frames):
            return
    raise AssertionError("the clock never stopped the learner")


def test_stops_at_the_threshold_and_leaves_evaluation_time_out():
    clock = FakeClock()
    sc = ScoreClock("a", threshold=80, budget_s=100, every_s=10, clock=clock)
    sc.evaluate = scripted(clock, [10, 50, 85], eval_cost=5)
    train(sc, clock, step=7)
    # training seconds 7 (not due), 14 (eval), 21 (eval), 28 (not due: next at 30), 35 (eval: 85)
    assert [p["seconds"] for p in sc.points] == [14, 21, 35]
    assert [p["frames"] for p in sc.points] == [2 * 2048, 3 * 2048, 5 * 2048]
    assert sc.eval_seconds == 15 and clock.t == 35 + 15
    row = sc.summary()
    assert row["reached"] and row["time_to_threshold_s"] == 35 and row["counted_s"] == 35
    assert row["frames_at_threshold"] == 5 * 2048 and row["final_score"] == 85
    assert row["evaluations"] == 3 and row["frames"] == 5 * 2048


def test_a_learner_that_never_reaches_counts_as_the_budget():
    clock = FakeClock()
    sc = ScoreClock("b", threshold=80, budget_s=30, every_s=10, clock=clock)
    sc.evaluate = scripted(clock, [10, 20, 30, 40], eval_cost=100)
    train(sc, clock, step=7)
    # 14 (eval), 21 (eval), 28 (not due), 35 (past the budget: last evaluation, stop)
    assert [p["seconds"] for p in sc.points] == [14, 21, 35]
    row = sc.summary()
    assert not row["reached"] and row["time_to_threshold_s"] is None
    assert row["counted_s"] == 30 and row["training_seconds"] == 35 and row["final_score"] == 30
    assert row["best_score"] == 30 and row["eval_seconds"] == 300


def test_evaluate_first_and_finish():
    clock = FakeClock()
    sc = ScoreClock("c", threshold=5, budget_s=30, every_s=10, clock=clock)
    sc.evaluate = scripted(clock, [1, 2], eval_cost=1)
    sc.start(evaluate_first=True)
    assert sc.points[0]["seconds"] == 0 and not sc.reached
    clock.t += 3
    assert not sc.tick(100)
    sc.finish(100)  # training ended for another reason: one more evaluation at its end
    sc.finish(100)  # and only one
    assert [p["frames"] for p in sc.points] == [0, 100]
    with pytest.raises(ValueError):
        ScoreClock("d", threshold=1, budget_s=0, every_s=1)


def _row(reached: bool, seconds: float, budget: float = 100.0) -> dict:
    return {"reached": reached, "counted_s": seconds if reached else budget}


def test_time_ratio():
    assert time_ratio(_row(True, 50), _row(True, 25)) == (2.0, "=")
    assert time_ratio(_row(False, 0), _row(True, 25)) == (4.0, ">=")
    assert time_ratio(_row(True, 50), _row(False, 0)) == (0.5, "<=")
    assert time_ratio(_row(False, 0), _row(False, 0)) == (None, "")


@needs("stable_baselines3", "bench")
def test_sb3_policy_scores_on_the_benchmark_env_as_sb3_acts_in_paint_v0(bank):
    """Same observation in both envs, and the wrapper's action is SB3's own deterministic action."""
    from tensordict import TensorDict

    from bench.sb3_paint import SB3Policy, make_ppo, make_vec_env
    from paint_rl.envs.benchmarks import evaluate, make_benchmark
    from paint_rl.envs.data import ImageSource
    from paint_rl.envs.painting_env import make_env
    from tests.conftest import synthetic_images

    kwargs = gym_env_kwargs(compose_config(["out_dir=unused"]))
    assert kwargs["critic_condition"] and kwargs["layout"] == "stacked" and kwargs["max_steps"] == 50
    kwargs["references"] = bank
    vec = make_vec_env(2, kwargs)
    torch.manual_seed(0)
    model = make_ppo(vec, n_steps=8, epochs=1, batch_size=16, seed=0)
    policy = SB3Policy(model)
    images = synthetic_images(2, seed=3)
    bench = make_benchmark(
        2, 3, seed=0, source=ImageSource(("a", "b"), tuple((lambda a=a: a) for a in images))
    )
    genv = vec.envs[0]
    start = {k: getattr(bench, k)[0].numpy() for k in ("target", "canvas", "position")}
    obs, _ = genv.reset(seed=0, options=start)
    expected, _ = model.predict(obs[None], deterministic=True)
    env = make_env(3, references=bank, critic_condition=True)
    td = env.reset(
        TensorDict(target=bench.target, canvas=bench.canvas, position=bench.position, batch_size=[3]),
        set_state=True,
    )
    np.testing.assert_array_equal(obs, td["observation"][0].numpy())
    action = policy(td)["action"]
    assert action.shape == (3, 6) and action.dtype == torch.float32
    np.testing.assert_allclose(action[0].numpy(), expected[0], rtol=0, atol=1e-6)
    result = evaluate(policy, bench, max_steps=3, t_min=1, report_steps=(1,))
    assert np.isfinite(result["score"])
    vec.close()


def test_validation_patches_come_from_the_training_images_not_the_benchmark():
    cfg = compose_config([])
    bench = score_patches(cfg, "benchmark", 8, 1234)
    val = score_patches(cfg, "validation", 8, 1234)
    assert bench.target.shape == val.target.shape
    assert not torch.equal(bench.target, val.target)
    from paint_rl.envs.benchmarks import make_benchmark
    from paint_rl.envs.data import ImageSource

    training = ImageSource.builtin().split()[0]  # the training split, as algo.select_best uses
    assert torch.equal(val.target, make_benchmark(2, 8, 1234, training).target)
    with pytest.raises(ValueError, match="patches"):
        score_patches(cfg, "test", 8, 1234)
