# ruff: noqa: F811  (the fixtures imported from test_train are redefined as arguments)
"""Gain ascent (paint_rl.learn.gain): the differentiable gain is the env's, its gradient climbs, the scheme."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from paint_rl.envs.sim import ActionDecoder
from paint_rl.learn.gain import GainAscentLoss, stroke_gain
from paint_rl.learn.search_bc import SearchCloneLoss, score_actions
from paint_rl.train.run import run
from tests.ssl_models import tiny_actor
from tests.test_search_bc import SEARCH_TINY, _csv_rows, _state
from tests.test_train import image_dir, make_cfg  # noqa: F401  (fixtures)

DECODER = ActionDecoder(41, 20, (1.0, 12.0))


@pytest.mark.parametrize("alpha", [1.0, 0.6])
def test_stroke_gain_is_the_exact_scored_gain(alpha):
    canvas, target, position, g = _state(16)
    actions = torch.rand(16, 6, generator=g)
    exact, _ = score_actions(canvas, target, position, actions[:, None], DECODER, colors="own", alpha=alpha)
    got = stroke_gain(canvas, target, position, actions, DECODER, alpha=alpha)
    assert torch.allclose(got, exact[:, 0], atol=1e-6)


def test_gradient_steps_turn_a_losing_stroke_into_a_winning_one():
    # the canvas already matches the target except for a dark bar across the middle; the stroke
    # starts off the bar, too wide and in the wrong colour, so it raises the loss. (Gradient ascent
    # finds a local optimum, a wide mid-grey stroke over the bar, not the best stroke: the search
    # and the cloning are what find that.)
    target = torch.ones(1, 3, 41, 41)
    target[:, :, 18:23, 5:36] = 0.1
    canvas = torch.ones(1, 3, 41, 41)
    canvas[:, :, 18:23, 5:36] = 0.1
    canvas[:, :, 18:23, 20:36] = 1.0  # the right half of the bar is still to paint
    position = torch.tensor([[14.0, 20.0]])
    action = torch.tensor([[0.5, 0.9, 0.8, 0.7, 0.7, 0.7]], requires_grad=True)
    start = float(stroke_gain(canvas, target, position, action.detach(), DECODER))
    assert start < 0
    stroke_gain(canvas, target, position, action, DECODER).sum().backward()
    assert bool((action.grad[0, :3] != 0).all())  # the rim carries the end point's and the width's gradients
    opt = torch.optim.Adam([action], lr=0.02)
    for _ in range(300):
        loss = -stroke_gain(canvas, target, position, action.clamp(0, 1), DECODER).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    end = float(stroke_gain(canvas, target, position, action.clamp(0, 1).detach(), DECODER))
    assert end > 0 and end > start


def test_gain_ascent_loss_reads_the_state_and_trains_the_actor():
    actor = tiny_actor()
    canvas, target, position, _ = _state(8)
    obs = torch.rand(8, 12, 41, 41)
    td = TensorDict(
        {
            "observation": obs,
            "canvas": canvas,
            "target": target,
            "position": position,
            "initial_loss": torch.full((8, 1), 0.1),
        },
        batch_size=[8],
    )
    loss_fn = GainAscentLoss(actor, DECODER, weight=2.0, hinge=1.0)
    out = loss_fn(td)
    assert out["loss_gain"].ndim == 0 and 0.0 <= float(out["lose_share"]) <= 1.0
    out["loss_gain"].backward()
    grads = [p.grad for p in actor.parameters() if p.grad is not None]
    assert grads and any(float(gr.abs().sum()) > 0 for gr in grads)
    # the value is the formula: r = gain / initial loss of the deterministic stroke
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        action = actor(td.select("observation").clone())["action"]
    r = stroke_gain(canvas, target, position, action, DECODER) / 0.1
    for margin in (0.0, 0.05):
        got = GainAscentLoss(actor, DECODER, weight=2.0, hinge=3.0, margin=margin)(td)["loss_gain"]
        want = -2.0 * (r.mean() - 3.0 * torch.relu(margin - r).mean())
        torch.testing.assert_close(got.detach(), want)
    # the other divisors: the canvas's loss before the stroke, the searched stroke's gain (floored)
    gain = r * 0.1
    current = (canvas - target).square().mean((1, 2, 3))
    searched = torch.linspace(-0.01, 0.05, 8)
    td["search_gain"] = searched[:, None]
    for scale, divisor in (("current", current), ("search", searched.clamp_min(1e-4))):
        got = GainAscentLoss(actor, DECODER, weight=2.0, hinge=3.0, scale=scale)(td)["loss_gain"]
        rs = gain / divisor
        torch.testing.assert_close(got.detach(), -2.0 * (rs.mean() - 3.0 * torch.relu(-rs).mean()))


@pytest.mark.parametrize("kind", ["nll", "mse"])
def test_one_actor_pass_gives_the_separate_losses_and_gradients(kind):
    # SearchCloneLoss(gain=...) computes cloning and gain ascent from one pass of the actor; the
    # values and the gradients must be those of ClampedBCLoss (TorchRL's BCLoss) plus GainAscentLoss
    actor = tiny_actor()
    canvas, target, position, g = _state(12)
    batch = TensorDict(
        observation=torch.rand(12, 12, 41, 41, generator=g),
        search_action=torch.rand(12, 6, generator=g).clamp(0.05, 0.95),
        canvas=canvas,
        target=target,
        position=position,
        initial_loss=torch.full((12, 1), 0.1),
        batch_size=[12],
    )
    gain = GainAscentLoss(actor, DECODER, weight=3.0, hinge=2.0)

    def grads(loss):
        actor.zero_grad()
        loss.backward()
        return [p.grad.clone() for p in actor.parameters()]

    bc = SearchCloneLoss(actor, None, kind=kind)(batch)["loss_bc"]
    ascent = gain(batch)
    expected = grads(bc + ascent["loss_gain"])
    fused = SearchCloneLoss(actor, None, kind=kind, gain=gain)(batch)
    assert set(fused.keys()) == {"loss_bc", "loss_gain", "lose_share"}
    torch.testing.assert_close(fused["loss_bc"], bc)
    torch.testing.assert_close(fused["loss_gain"], ascent["loss_gain"])
    torch.testing.assert_close(fused["lose_share"], ascent["lose_share"])
    got = grads(fused["loss_bc"] + fused["loss_gain"])
    assert any(float(e.abs().sum()) > 0 for e in expected)
    for e, o in zip(expected, got, strict=True):
        torch.testing.assert_close(o, e)
    with pytest.raises(ValueError, match="same actor"):
        SearchCloneLoss(tiny_actor(), None, gain=gain)


def test_gain_ascent_rejects_what_it_cannot_differentiate():
    with pytest.raises(ValueError, match="round brush"):
        GainAscentLoss(tiny_actor(), DECODER, brush="soft")
    with pytest.raises(ValueError, match="hinge"):
        GainAscentLoss(tiny_actor(), DECODER, hinge=-1.0)
    with pytest.raises(ValueError, match="margin"):
        GainAscentLoss(tiny_actor(), DECODER, margin=-1.0)
    with pytest.raises(ValueError, match="scale"):
        GainAscentLoss(tiny_actor(), DECODER, scale="final")


def test_search_scheme_with_gain_ascent_end_to_end(tmp_path, make_cfg):
    out = tmp_path / "gain"
    gain = ["algo.search_gain_weight=10", "algo.search_gain_hinge=5", "algo.search_bc_weight=0.5"]
    metrics = run(make_cfg(out, *SEARCH_TINY, *gain))
    assert metrics["frames"] == 256
    shares = [float(r.split(",")[1]) for r in _csv_rows(out, "train/lose_share")]
    assert len(shares) == 4 and all(0.0 <= s <= 1.0 for s in shares)
    assert len(_csv_rows(out, "train/gain_loss")) == 4


@pytest.mark.parametrize("scale", ["current", "search"])
def test_gain_ascent_scales_run_end_to_end(scale, tmp_path, make_cfg):
    out = tmp_path / scale
    gain = ["algo.search_gain_weight=10", "algo.search_gain_hinge=5", f"algo.search_gain_scale={scale}"]
    assert run(make_cfg(out, *SEARCH_TINY, *gain))["frames"] == 256
    losses = [float(r.split(",")[1]) for r in _csv_rows(out, "train/gain_loss")]
    assert len(losses) == 4 and all(math.isfinite(x) for x in losses)
