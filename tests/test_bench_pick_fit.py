# ruff: noqa: F811  (the fixtures imported from test_train are redefined as arguments)
"""bench/pick_fit.py: its loss is the cell term's, its fit lowers the held-out regret, and the
policy it saves loads as the checkpoint's policy with a selection head."""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
from pick_fit import features, fit, recorder, save, with_head  # noqa: E402

from paint_rl.envs.sim import ActionDecoder  # noqa: E402
from paint_rl.learn.models import squash  # noqa: E402
from paint_rl.learn.search_bc import cell_choice_loss, score_actions  # noqa: E402
from paint_rl.learn.spatial import make_spatial_actor  # noqa: E402
from paint_rl.train import checkpoint as ckpt  # noqa: E402
from paint_rl.train.run import run  # noqa: E402
from tests.test_spatial import _cell_loss, _replayed_states  # noqa: E402
from tests.test_train import image_dir, make_cfg  # noqa: E402, F401  (fixtures)

OBS = (12, 41, 41)


def _recorded(actor, b=48):
    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    store: dict = {}
    td = _replayed_states(b)
    recorder(actor, decoder, store)(td.select("observation", "canvas", "target", "position").clone())
    return td, {k: torch.cat(v) for k, v in store.items()}, decoder


def test_the_loss_is_the_cell_term_and_the_fit_lowers_the_held_out_regret():
    torch.manual_seed(0)
    actor = make_spatial_actor(OBS, pick=8)
    net = actor.module[0].module
    with torch.no_grad():  # cells' strokes that differ from state to state, as a trained head's do
        net.head.weight.normal_(0, 0.3)
    td, data, decoder = _recorded(actor)
    # what the recorder keeps: the features and every cell's exact gain on each state
    cells, glob, logits, loc = features(net, td["observation"])
    torch.testing.assert_close(data["logits"], logits)
    gains, _ = score_actions(td["canvas"], td["target"], td["position"], squash(loc), decoder, colors="own")
    torch.testing.assert_close(data["gains"], gains)
    # the same cross-entropy as SearchCloneLoss's cell term, hard and soft
    pick = logits + net.pick(cells, glob, net.trunk._run)
    for t in (0.0, 0.5):
        loss_fn, _ = _cell_loss(actor, temperature=t)
        want = loss_fn(td)["loss_cell"]
        torch.testing.assert_close(cell_choice_loss(pick, gains, t), want, atol=1e-5, rtol=1e-5)
    # all states in both halves: a head that memorises them lowers the regret
    twice = {k: torch.cat([v, v]) for k, v in data.items()}
    out = fit(
        net, twice, epochs=40, lr=3e-2, temperature=0.0, batch=32, generator=torch.Generator().manual_seed(0)
    )
    assert out["states"] == 96
    assert out["held_regret_before"] == out["held_regret_no_head"] > 0
    assert out["held_regret_after"] < 0.7 * out["held_regret_before"], out


def test_a_saved_fit_loads_as_the_checkpoints_policy_with_a_head(tmp_path, make_cfg):
    tiny = ["algo=search", "model=spatial_prior", "algo.search_proposals=4", "algo.search_uniform=2"]
    first = tmp_path / "mixture"
    run(make_cfg(first, *tiny, "algo.search_batch_size=32", "algo.search_updates=1", "algo.total_frames=64"))
    actor, critic, data, cfg = with_head(str(first), 8)
    save(str(tmp_path / "fitted.pt"), actor, critic, data, cfg)
    before, _, _ = ckpt.load_policy(first)
    after, _, loaded = ckpt.load_policy(tmp_path / "fitted.pt")
    assert loaded.model.pick == 8
    obs = torch.rand(5, *OBS)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        a0 = before(TensorDict({"observation": obs}, [5]))["action"]
        a1 = after(TensorDict({"observation": obs}, [5]))["action"]
    torch.testing.assert_close(a1, a0)  # the head starts at zero
