"""BC and value losses, the SSL phase, the pairs format, and the schemes on tiny models."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import BCLoss

from paint_rl.envs.painting_env import make_env
from paint_rl.envs.transforms import PaintObservation
from paint_rl.learn.losses import (
    ClampedBCLoss,
    PairsError,
    ValueRegressionLoss,
    load_pairs,
    make_bc_loss,
    save_pairs,
    ssl_phase,
)
from paint_rl.learn.relabel import GoalRelabel, relabel_trajectories
from paint_rl.learn.rollout import collect_trajectories
from paint_rl.learn.ssl import bc_from_pairs, ssl_round
from tests.ssl_models import tiny_actor, tiny_critic

OBS = (12, 41, 41)


def _data(n: int = 16, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(n, *OBS, generator=g)
    # learnable targets: the action and the value depend on the mean brightness of the canvas crop
    level = obs[:, 0:3].mean((1, 2, 3))
    action = torch.stack([level, 1 - level, torch.full_like(level, 0.3), level, level, level], -1)
    return TensorDict(
        observation=obs, action=action.clamp(0, 1), value_target=2 * level[:, None] - 1, batch_size=[n]
    )


@pytest.mark.parametrize("kind", ["nll", "mse"])
def test_bc_loss_keys_scalar_gradients(kind):
    actor = tiny_actor()
    loss = make_bc_loss(actor, kind)
    assert isinstance(loss, BCLoss)
    out = loss(_data())
    assert set(out.keys()) == {"loss_bc"}
    value = out["loss_bc"]
    assert value.shape == () and torch.isfinite(value)
    value.backward()
    for name, p in actor.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_bc_nll_matches_log_likelihood_of_clamped_actions():
    actor = tiny_actor()
    data = _data()
    data["action"][:4] = 0.0  # on the bound: clamped into [eps, 1 - eps]
    data["action"][4:8] = 1.0
    loss = make_bc_loss(actor, "nll", eps=1e-3)(data)["loss_bc"]
    with torch.no_grad():
        dist = actor.get_dist(data.clone())
        expected = -dist.log_prob(data["action"].clamp(1e-3, 1 - 1e-3)).mean()
    torch.testing.assert_close(loss.detach(), expected)
    # unclamped, TanhNormal's density at the bounds is far larger in magnitude
    raw = BCLoss(actor)(data)["loss_bc"].detach()
    assert raw > loss.detach() + 10


def test_bc_mse_is_eq5_on_the_deterministic_action():
    actor = tiny_actor()
    data = _data()
    loss = make_bc_loss(actor, "mse")(data)["loss_bc"]
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        predicted = actor(data.clone())["action"]
    torch.testing.assert_close(loss.detach(), F.mse_loss(predicted, data["action"].clamp(1e-3, 1 - 1e-3)))


def test_bc_loss_rejects_bad_options():
    with pytest.raises(ValueError, match="kind"):
        make_bc_loss(tiny_actor(), "l1")
    plain = TensorDictModule(nn.Linear(3, 6), in_keys=["observation"], out_keys=["action"])
    with pytest.raises(ValueError, match="loc"):
        ClampedBCLoss(plain, kind="nll")
    ClampedBCLoss(plain, kind="mse")  # a deterministic actor clones through Eq. 5


def test_value_regression_loss():
    critic = tiny_critic()
    loss_fn = ValueRegressionLoss(critic)
    data = _data()
    out = loss_fn(data)
    assert set(out.keys()) == {"loss_value"} and out["loss_value"].shape == ()
    with torch.no_grad():
        expected = F.mse_loss(critic(data.clone())["state_value"], data["value_target"])
    torch.testing.assert_close(out["loss_value"].detach(), expected)
    out["loss_value"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in critic.parameters())
    # renamed keys
    renamed = ValueRegressionLoss(critic, coef=2.0)
    renamed.set_keys(value_target="q_hat")
    moved = data.clone().rename_key_("value_target", "q_hat")
    torch.testing.assert_close(renamed(moved)["loss_value"].detach(), 2 * expected)
    assert "q_hat" in renamed.in_keys
    with pytest.raises(KeyError, match="value_target"):
        loss_fn(data.exclude("value_target"))


def test_ssl_phase_lowers_the_losses():
    torch.manual_seed(0)
    actor, critic = tiny_actor(), tiny_critic()
    data = _data(64)
    bc = make_bc_loss(actor)
    with torch.no_grad():
        before = float(bc(data)["loss_bc"])
        value_before = float(ValueRegressionLoss(critic)(data)["loss_value"])
    metrics = ssl_phase(
        actor, critic, data, epochs=10, batch_size=32, lr=3e-3, generator=torch.Generator().manual_seed(0)
    )
    with torch.no_grad():
        after = float(bc(data)["loss_bc"])
        value_after = float(ValueRegressionLoss(critic)(data)["loss_value"])
    assert after < before - 1.0, (before, after)
    assert value_after < 0.5 * value_before, (value_before, value_after)
    assert metrics["train/bc_loss"] < metrics["train/bc_loss_first_epoch"]
    assert metrics["train/ssl_updates"] == 10 * 2 and metrics["train/ssl_samples"] == 64
    assert {"train/value_loss", "train/grad_norm", "time/ssl_s"} <= metrics.keys()


def test_ssl_phase_is_reproducible_and_checks_input():
    runs = []
    for _ in range(2):
        torch.manual_seed(1)
        actor = tiny_actor()
        runs.append(
            ssl_phase(
                actor, None, _data(32), epochs=1, batch_size=8, generator=torch.Generator().manual_seed(3)
            )
        )
    assert runs[0]["train/bc_loss"] == runs[1]["train/bc_loss"]
    assert "train/value_loss" not in runs[0]
    with pytest.raises(ValueError, match="no samples"):
        ssl_phase(tiny_actor(), None, _data(4)[:0])
    with pytest.raises(ValueError, match="flat"):
        ssl_phase(tiny_actor(), None, _data(4).unsqueeze(0))


@pytest.mark.parametrize("suffix", [".pt", ".npz"])
def test_pairs_round_trip(tmp_path, suffix):
    data = _data(8)
    path = save_pairs(
        tmp_path / f"pairs{suffix}", data["observation"], data["action"], meta={"layout": "stacked"}
    )
    pairs = load_pairs(path)
    assert pairs.shape == (8,)
    torch.testing.assert_close(pairs["observation"], data["observation"])
    torch.testing.assert_close(pairs["action"], data["action"])


def test_pairs_bad_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_pairs(tmp_path / "missing.pt")
    text = tmp_path / "notes.pt"
    text.write_text("not a torch file")
    with pytest.raises(PairsError, match="notes.pt"):
        load_pairs(text)
    (tmp_path / "pairs.csv").write_text("1,2")
    with pytest.raises(PairsError, match=r"\.csv"):
        load_pairs(tmp_path / "pairs.csv")
    torch.save([1, 2, 3], tmp_path / "list.pt")
    with pytest.raises(PairsError, match="dict"):
        load_pairs(tmp_path / "list.pt")
    torch.save({"observation": torch.zeros(3, 2)}, tmp_path / "noact.pt")
    with pytest.raises(PairsError, match="'action'"):
        load_pairs(tmp_path / "noact.pt")
    np.savez(tmp_path / "short.npz", observation=np.zeros((3, 2)), action=np.zeros((2, 6)))
    with pytest.raises(PairsError, match="3 observations but 2 actions"):
        load_pairs(tmp_path / "short.npz")
    torch.save({"observation": torch.zeros(2, 2), "action": torch.full((2, 6), 2.0)}, tmp_path / "range.pt")
    with pytest.raises(PairsError, match=r"\[0, 1\]"):
        load_pairs(tmp_path / "range.pt")
    with pytest.raises(ValueError, match="npz"):
        save_pairs(tmp_path / "x.txt", torch.zeros(2, 2), torch.zeros(2, 6))


def test_bc_from_pairs(tmp_path):
    torch.manual_seed(0)
    data = _data(32)
    path = save_pairs(tmp_path / "expert.pt", data["observation"], data["action"])
    actor = tiny_actor()
    metrics = bc_from_pairs(
        actor, path, epochs=8, batch_size=16, lr=3e-3, generator=torch.Generator().manual_seed(0)
    )
    assert metrics["train/bc_loss"] < metrics["train/bc_loss_first_epoch"]


def test_ssl_only_round_end_to_end(bank):
    """ "SSL only": one round of cloning on relabelled rollouts of the random policy (seconds)."""
    torch.manual_seed(0)
    env = make_env(4, references=bank, seed=0, max_steps=8, critic_condition=True, t_min=3)
    actor, critic = tiny_actor(), tiny_critic()
    metrics = ssl_round(
        env,
        actor,
        critic,
        policy="random",
        n_episodes=8,
        gamma=0.9,
        epochs=3,
        batch_size=16,
        generator=torch.Generator().manual_seed(0),
    )
    assert metrics["train/relabel_kept"] == 8 and metrics["train/relabel_dropped"] == 0
    assert metrics["train/ssl_samples"] >= 8 * 4  # the critic condition ends episodes after t_min + 1
    assert all(np.isfinite(v) for v in metrics.values())
    # the cloned actor paints in the env
    assert env.rollout(3, actor)["action"].shape == (4, 3, 6)


def test_ssl_phase_on_states_builds_observations_per_batch(bank):
    """Samples holding the state plus a PaintObservation on the buffer train exactly like samples
    holding the observation."""
    env = make_env(2, references=bank, seed=0, max_steps=4)
    trajectories = collect_trajectories(env, None, 4, torch.Generator().manual_seed(0))
    relabel = GoalRelabel.from_env(env)
    runs = []
    for with_observation in (True, False):
        samples = relabel_trajectories(trajectories, relabel, with_observation=with_observation)
        torch.manual_seed(2)
        actor, critic = tiny_actor(), tiny_critic()
        runs.append(
            ssl_phase(
                actor,
                critic,
                samples,
                epochs=1,
                batch_size=4,
                generator=torch.Generator().manual_seed(0),
                transform=None if with_observation else PaintObservation(),
            )
        )
    assert runs[0]["train/bc_loss"] == pytest.approx(runs[1]["train/bc_loss"], rel=1e-5)
    assert runs[0]["train/value_loss"] == pytest.approx(runs[1]["train/value_loss"], rel=1e-5)
