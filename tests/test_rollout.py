"""collect_trajectories: whole episodes, padded, seeded."""

from __future__ import annotations

import pytest
import torch

from paint_rl.envs.painting_env import make_env
from paint_rl.envs.policies import UniformPolicy
from paint_rl.learn.rollout import collect_trajectories
from tests.ssl_models import tiny_actor

MASK = ("collector", "mask")


def _check_whole_episodes(td, n):
    assert td.batch_dims == 2 and td.shape[0] == n
    mask = td.get(MASK)
    last = mask.sum(1) - 1
    rows = torch.arange(n)
    assert (td["step_count"][:, 0, 0] == 0).all()
    assert td["next", "done"][rows, last].all()
    # the episode is contiguous: the next canvas of step j is the canvas of step j + 1
    inner = mask[:, 1:]
    same = (td["next", "canvas"][:, :-1] == td["canvas"][:, 1:]).flatten(2).all(-1)
    assert same[inner].all()


@pytest.mark.parametrize("policy", ["random", "actor"])
def test_collect_whole_episodes_seeded(bank, policy):
    runs = []
    for _ in range(2):
        torch.manual_seed(0)
        env = make_env(3, references=bank, seed=0, max_steps=5, critic_condition=True, t_min=2)
        painter = None if policy == "random" else tiny_actor()
        td = collect_trajectories(env, painter, 4, torch.Generator().manual_seed(5), traj_format="padded")
        _check_whole_episodes(td, 4)
        runs.append(td["action"])
    torch.testing.assert_close(runs[0], runs[1])
    assert ((runs[0] >= 0) & (runs[0] <= 1)).all()


def test_collect_cat_layout(bank):
    env = make_env(3, references=bank, seed=0, max_steps=5, critic_condition=True, t_min=2)
    td = collect_trajectories(env, None, 4, torch.Generator().manual_seed(5))
    assert td.batch_dims == 1
    done = td["next", "done"][:, 0]
    assert int(done.sum()) == 4 and bool(done[-1])
    starts = torch.cat([torch.tensor([True]), done[:-1]])
    assert (td["step_count"][starts, 0] == 0).all() and (td["step_count"][~starts, 0] > 0).all()


def test_uniform_policy_and_bad_input(bank):
    g = torch.Generator().manual_seed(0)
    env = make_env(2, references=bank, seed=0, max_steps=3)
    td = UniformPolicy(6, g)(env.reset())
    assert td["action"].shape == (2, 6)
    with pytest.raises(ValueError, match="n_episodes"):
        collect_trajectories(env, None, 0)


def test_chunked_collection_drops_keys_and_keeps_the_episode_count(bank):
    env = make_env(8, critic_condition=True, max_steps=6, references=bank, seed=0)
    td = collect_trajectories(env, None, 20, chunk=7, drop_keys=("observation", ("next", "observation")))
    assert int(td["next", "done"].sum()) == 20
    assert "observation" not in td and ("next", "observation") not in td.keys(True)
