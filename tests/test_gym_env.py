"""The Gymnasium env: registration, the official checker, determinism, agreement with PaintingEnv."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict

import paint_rl  # noqa: F401  (registers paint_rl/Paint-v0)
from paint_rl.envs.gym_env import ENV_ID, PaintGymEnv, register_envs
from paint_rl.envs.painting_env import make_env


@pytest.mark.parametrize("layout", ["stacked", "tiled"])
def test_gymnasium_checker(bank, layout):
    env = gymnasium.make(ENV_ID, references=bank, layout=layout, critic_condition=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports problems as warnings too
        check_env(env.unwrapped, skip_render_check=False)
    shape = (12, 41, 41) if layout == "stacked" else (3, 82, 82)
    assert env.observation_space == gymnasium.spaces.Box(0.0, 1.0, shape, np.float32)
    assert env.action_space == gymnasium.spaces.Box(0.0, 1.0, (6,), np.float32)


def test_registration_in_one_place():
    assert ENV_ID == "paint_rl/Paint-v0"
    assert gymnasium.spec(ENV_ID).entry_point == "paint_rl.envs.gym_env:PaintGymEnv"
    register_envs()  # idempotent
    assert isinstance(gymnasium.make(f"paint_rl:{ENV_ID}").unwrapped, PaintGymEnv)


def run(env, seed, n=8):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    traj = [(obs, info["loss"])]
    for _ in range(n):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        traj.append((obs, reward, terminated, truncated, info["loss"]))
    return traj


def test_seeded_reset_is_deterministic(bank):
    a = gymnasium.make(ENV_ID, references=bank, start="image")
    b = gymnasium.make(ENV_ID, references=bank, start="image")
    ta, tb = run(a, 11), run(b, 11)
    for x, y in zip(ta, tb, strict=True):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    tc = run(a, 12)
    assert not np.array_equal(ta[0][0], tc[0][0])
    # Unseeded resets continue the seeded sequence.
    a.reset(seed=5)
    b.reset(seed=5)
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])


def test_same_steps_as_the_torchrl_env(bank):
    """Same start state and actions: the Gymnasium env and PaintingEnv agree to the bit."""
    genv = gymnasium.make(ENV_ID, references=bank, start="image", max_steps=6, alpha=0.8)
    tenv = make_env(1, references=bank, start="image", max_steps=6, alpha=0.8)
    obs, info = genv.reset(seed=3)
    state = genv.unwrapped._state
    td = tenv.reset(
        TensorDict({k: state[k].clone() for k in ("canvas", "target", "position")}, batch_size=[1]),
        set_state=True,
    )
    np.testing.assert_array_equal(obs, td["observation"][0].numpy())
    g = torch.Generator().manual_seed(0)
    for _t in range(6):
        action = torch.rand(1, 6, generator=g)
        obs, reward, terminated, truncated, info = genv.step(action[0].numpy())
        td["action"] = action
        out = tenv.step(td)["next"]
        np.testing.assert_array_equal(obs, out["observation"][0].numpy())
        assert reward == float(out["reward"])
        assert info["loss"] == float(out["loss"])
        assert (terminated, truncated) == (bool(out["terminated"]), bool(out["truncated"]))
        td = out
    assert truncated and info["step_count"] == 6


def test_reset_options_and_render(bank):
    env = gymnasium.make(ENV_ID, references=bank, render_mode="rgb_array")
    target = np.full((3, 41, 41), 0.25, np.float32)
    obs, info = env.reset(seed=0, options={"target": target, "position": [10.0, 30.0]})
    assert info["initial_loss"] == pytest.approx(0.75**2)
    np.testing.assert_allclose(obs[3:6], 0.25 * (obs[3:6] > 0))  # target crop: 0.25 inside, 0 outside
    frame = env.render()
    assert frame.shape == (41, 83, 3) and frame.dtype == np.uint8
    assert (frame[:, :41] == 255).all() and (frame[:, 42:] == 64).all()
    with pytest.raises(ValueError, match="render_mode"):
        PaintGymEnv(references=bank, render_mode="human")


def test_bad_actions(bank):
    env = gymnasium.make(ENV_ID, references=bank).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0.5, np.nan, 0.5, 0.5, 0.5, 0.5], np.float32))
    with pytest.raises(ValueError, match="6 values"):
        env.step(np.zeros(5, np.float32))
    env.reset(seed=1)
    wild = env.step(np.array([2.0, -1.0, 9.0, -0.5, 0.3, 1.5]))
    env.reset(seed=1)
    tame = env.step(np.array([1.0, 0.0, 1.0, 0.0, 0.3, 1.0]))
    np.testing.assert_array_equal(wild[0], tame[0])
    assert wild[1:] == tame[1:]


def test_vector_env(bank):
    envs = gymnasium.vector.SyncVectorEnv(
        [lambda: gymnasium.make(ENV_ID, references=bank, max_steps=3) for _ in range(4)]
    )
    obs, info = envs.reset(seed=0)
    assert obs.shape == (4, 12, 41, 41)
    for _ in range(3):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.shape == (4,) and truncated.all()
    envs.close()
