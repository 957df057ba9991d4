"""bench/cell_choice.py: its policies paint the most likely cell's mean, or the best cell's."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
from cell_choice import cell_policy, check_modes  # noqa: E402

from paint_rl.envs.observation import build_observation  # noqa: E402
from paint_rl.envs.sim import ActionDecoder  # noqa: E402
from paint_rl.learn.search_bc import score_actions  # noqa: E402
from paint_rl.learn.spatial import make_spatial_actor  # noqa: E402


def test_argmax_is_the_deterministic_policy_and_all_gains_at_least_as_much():
    torch.manual_seed(0)
    actor = make_spatial_actor((12, 41, 41), mix_channels=16)
    with torch.no_grad():  # cells' strokes that differ, as a trained head's do
        actor.module[0].module.head.weight.normal_(0, 0.3)
    g = torch.Generator().manual_seed(1)
    canvas, target = torch.rand(6, 3, 41, 41, generator=g), torch.rand(6, 3, 41, 41, generator=g)
    position = torch.rand(6, 2, generator=g) * 40
    obs = build_observation(canvas, target, position)
    decoder = ActionDecoder(41, 20, (1.0, 12.0))

    def painted(mode):
        td = TensorDict(observation=obs, canvas=canvas, target=target, position=position, batch_size=[6])
        action = cell_policy(actor, decoder, mode)(td)["action"]
        return action, score_actions(canvas, target, position, action[:, None], decoder, colors="own")[0][
            :, 0
        ]

    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        det = actor(TensorDict(observation=obs, batch_size=[6]))["action"]
    argmax, gain_argmax = painted("argmax")
    torch.testing.assert_close(argmax, det)
    _, gain_top3 = painted("top3")
    _, gain_all = painted("all")
    assert bool((gain_top3 >= gain_argmax - 1e-7).all()) and bool((gain_all >= gain_top3 - 1e-7).all())
    assert float(gain_all.sum()) > float(gain_argmax.sum())


def test_bad_modes_are_refused():
    assert check_modes("argmax, top5,all") == ["argmax", "top5", "all"]
    for bad in ("top0", "best", "top", ""):
        with pytest.raises(SystemExit):
            check_modes(bad)
