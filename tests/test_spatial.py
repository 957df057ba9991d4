# ruff: noqa: F811  (the fixtures imported from test_train are redefined as arguments)
"""The spatial mixture actor (paint_rl.learn.spatial): its distribution, cells, cloning, PPO, CLI."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import TanhNormal
from torchrl.objectives import ClipPPOLoss

from paint_rl.learn.losses import ClampedBCLoss
from paint_rl.learn.models import make_actor, make_models
from paint_rl.learn.search_bc import actor_proposals, mixture_proposals, squash
from paint_rl.learn.spatial import SpatialMixture, make_spatial_actor, make_spatial_models
from paint_rl.train import checkpoint as ckpt
from paint_rl.train.run import run
from tests.test_train import image_dir, make_cfg  # noqa: F401  (fixtures)

OBS = (12, 41, 41)


def _params(b=4, g=5, a=6, seed=0):
    gen = torch.Generator().manual_seed(seed)
    logits = torch.randn(b, g, generator=gen)
    loc = torch.randn(b, g, a, generator=gen)
    scale = torch.rand(b, g, a, generator=gen) + 0.2
    return logits, loc, scale


def test_one_cell_is_the_tanh_normal():
    _, loc, scale = _params(g=1)
    action = torch.rand(4, 6, generator=torch.Generator().manual_seed(1)) * 0.9 + 0.05
    mix = SpatialMixture(torch.zeros(4, 1), loc, scale)
    tanh = TanhNormal(loc[:, 0], scale[:, 0], low=0.0, high=1.0)
    torch.testing.assert_close(mix.log_prob(action), tanh.log_prob(action), atol=1e-4, rtol=1e-5)


def test_log_prob_is_the_weighted_sum_of_the_cells_densities():
    logits, loc, scale = _params()
    action = torch.rand(4, 6, generator=torch.Generator().manual_seed(2)) * 0.9 + 0.05
    weights = torch.softmax(logits, -1)
    dens = torch.stack(
        [TanhNormal(loc[:, j], scale[:, j], low=0.0, high=1.0).log_prob(action).exp() for j in range(5)], -1
    )
    expected = (weights * dens).sum(-1).log()
    torch.testing.assert_close(
        SpatialMixture(logits, loc, scale).log_prob(action), expected, rtol=1e-4, atol=1e-4
    )


def test_density_integrates_to_one_in_one_dimension():
    logits = torch.tensor([[0.3, -1.0, 2.0]])
    loc = torch.tensor([[[-1.0], [0.5], [1.2]]])
    scale = torch.tensor([[[0.3], [0.6], [0.2]]])
    grid = torch.linspace(1e-4, 1 - 1e-4, 20001)
    dens = SpatialMixture(logits, loc, scale).log_prob(grid.view(-1, 1, 1)).exp()[:, 0]
    assert abs(float(torch.trapezoid(dens, grid)) - 1.0) < 2e-3


def test_sampling_follows_the_cells_and_deterministic_is_the_top_cell_mean():
    logits, loc, scale = _params(b=2, g=3)
    logits = torch.tensor([[0.0, 20.0, 0.0], [0.0, 0.0, 20.0]])  # cell 1, then cell 2, nearly surely
    scale = torch.full_like(scale, 1e-3)
    mix = SpatialMixture(logits, loc, scale)
    torch.testing.assert_close(mix.deterministic_sample, squash(torch.stack([loc[0, 1], loc[1, 2]])))
    torch.manual_seed(0)
    samples = mix.sample((50,))
    assert samples.shape == (50, 2, 6) and samples.min() > 0 and samples.max() < 1
    torch.testing.assert_close(samples.mean(0), mix.deterministic_sample, atol=1e-2, rtol=0)
    with pytest.raises(ValueError, match="do not match"):
        SpatialMixture(logits, loc[:, :2], scale[:, :2])


def test_the_actor_writes_one_gaussian_per_cell_around_the_brush():
    actor = make_spatial_actor(OBS)
    td = actor(TensorDict(observation=torch.rand(3, *OBS), batch_size=[3]))
    assert td["logits"].shape == (3, 81) and td["loc"].shape == (3, 81, 6) and td["scale"].shape == (3, 81, 6)
    assert td["action"].shape == (3, 6) and td["action"].min() > 0 and td["action"].max() < 1
    net = actor.module[0].module
    end = squash(td["loc"][..., :2])  # the head starts at zero: every cell's end point is its centre
    torch.testing.assert_close(end[0], net.centre)
    assert net.grid == (9, 9)
    # a cell starts at the centre of its 8 x 8 receptive field: crop pixel 4 i + 3.5, of 0 .. 40
    # (the brush at 20, the action's 0 and 1 at 20 -/+ max_move = 0 and 40)
    assert net.centre[0].tolist() == pytest.approx([3.5 / 40, 3.5 / 40])
    assert net.centre[40].tolist() == pytest.approx([19.5 / 40, 19.5 / 40])
    assert net.centre[80].tolist() == pytest.approx([35.5 / 40, 35.5 / 40])
    assert torch.isfinite(td["action_log_prob"]).all()


def _two_strokes():
    """32 copies of one observation, cloned onto two strokes that alternate (``dw`` 0.15 and 0.85)."""
    torch.manual_seed(0)
    obs = torch.rand(1, *OBS).expand(32, *OBS).contiguous()
    left = torch.tensor([0.5, 0.15, 0.6, 0.2, 0.3, 0.4])
    right = torch.tensor([0.5, 0.85, 0.6, 0.2, 0.3, 0.4])
    targets = torch.stack([left if i % 2 else right for i in range(32)])
    return TensorDict(observation=obs, action=targets, batch_size=[32]), left


def _share_on_a_mode(actor, data, steps=300, lr=3e-4):
    """Clone ``actor`` onto :func:`_two_strokes`; the share of the checks (every 10 steps from the
    100th on) where its deterministic ``dw`` is within 0.1 of a mode, and its last action.

    At this learning rate a mixture's sharp peaks make the NLL spike now and then and its stroke
    leaves the mode for a few dozen steps; when that happens depends on float rounding (the torch
    thread count, the convolutions' memory format), so one check at a fixed step would be a coin
    flip. The share over 21 checks is not."""
    loss_fn, hits = ClampedBCLoss(actor, kind="nll"), []
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    for step in range(1, steps + 1):
        loss = loss_fn(data.clone())["loss_bc"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step >= 100 and step % 10 == 0:
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                action = actor(data[:1].clone())["action"][0]
            hits.append(min(abs(float(action[1]) - 0.15), abs(float(action[1]) - 0.85)) < 0.1)
    return sum(hits) / len(hits), action


def test_cloning_two_equally_good_strokes_picks_one_not_their_average():
    """The reason for the mixture: demonstrations that jump between two strokes for the same
    observation. The Gaussian actor's deterministic stroke lands between them; the mixture's on one."""
    data, left = _two_strokes()
    torch.manual_seed(0)
    share, mixture = _share_on_a_mode(make_spatial_actor(OBS), data)
    gaussian_share, gaussian = _share_on_a_mode(make_actor(OBS), data)
    assert share >= 0.6, (share, mixture)
    assert gaussian_share == 0.0 and abs(float(gaussian[1]) - 0.5) < 0.1, gaussian  # between the two
    # the Gaussian fits what the two strokes share; the mixture's most likely cell can be one that
    # became so a few steps ago, its width and colour still half-fitted, so they are not checked
    torch.testing.assert_close(gaussian[2:], left[2:], atol=0.05, rtol=0)


def test_mixture_proposals_start_deterministic_and_are_seeded():
    logits, loc, scale = _params(b=3, g=7)
    a = mixture_proposals(logits, loc, scale, 6, torch.Generator().manual_seed(3), temperature=2.0)
    b = mixture_proposals(logits, loc, scale, 6, torch.Generator().manual_seed(3), temperature=2.0)
    assert a.shape == (3, 6, 6) and torch.equal(a, b)
    torch.testing.assert_close(a[:, 0], SpatialMixture(logits, loc, scale).deterministic_sample)
    assert not torch.allclose(a[:, 1], a[:, 0])
    actor = make_spatial_actor(OBS)
    obs = torch.rand(2, *OBS)
    cand = actor_proposals(actor, obs, 4, torch.Generator().manual_seed(0))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        det = actor(TensorDict(observation=obs, batch_size=[2]))["action"]
    torch.testing.assert_close(cand[:, 0], det)


def test_ppo_loss_trains_the_mixture_actor():
    actor, critic = make_spatial_models(OBS)
    td = TensorDict(observation=torch.rand(8, *OBS), batch_size=[8])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        actor(td)
    td["advantage"] = torch.randn(8, 1)
    td["value_target"] = torch.randn(8, 1)
    loss_fn = ClipPPOLoss(actor, critic, entropy_coeff=0.01)
    out = loss_fn(td)  # the entropy bonus is TorchRL's Monte-Carlo estimate (no closed form)
    total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
    assert torch.isfinite(total)
    total.backward()
    head = actor.module[0].module.head.weight
    assert head.grad is not None and head.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="shared_trunk"):
        make_spatial_models(OBS, shared_trunk=True)


def test_search_scheme_trains_and_reloads_a_spatial_policy(tmp_path, make_cfg):
    out = tmp_path / "spatial"
    tiny = ["algo=search", "model=spatial", "algo.search_proposals=4", "algo.search_uniform=2"]
    metrics = run(make_cfg(out, *tiny, "algo.search_batch_size=32", "algo.search_updates=2"))
    assert metrics["frames"] == 256 and math.isfinite(metrics["eval/benchmark2/score"])
    actor, critic, cfg = ckpt.load_policy(out)
    assert cfg.model.name == "spatial"
    td = actor(TensorDict(observation=torch.rand(2, *OBS), batch_size=[2]))
    assert td["logits"].shape == (2, 81) and critic(td)["state_value"].shape == (2, 1)


#: Shapes of the spatial branch's mixing convolution: the default 3 x 3 at the trunk's width, and
#: two narrow ones (``model.mix_kernel``, ``model.mix_channels``).
BRANCHES = [{}, {"mix_kernel": 1, "mix_channels": 32}, {"mix_kernel": 3, "mix_channels": 16}]


@pytest.mark.parametrize("branch", BRANCHES, ids=["3x3-64", "1x1-32", "3x3-16"])
def test_a_prior_mixture_starts_as_the_gaussian_actors_deterministic_policy(branch):
    from paint_rl.learn.spatial import spatial_state_from_gaussian

    torch.manual_seed(0)
    gaussian = make_actor(OBS)
    mixture = make_spatial_actor(OBS, prior=True, **branch)
    head = gaussian.module[0].module[1]
    net = mixture.module[0].module
    gen = torch.Generator().manual_seed(2)
    td = TensorDict(observation=torch.rand(4, *OBS, generator=gen), batch_size=[4])
    ends = []
    for _ in range(24):  # end points all over the crop, so that every region of cells is exercised
        with torch.no_grad():
            head.weight[:2].zero_()
            head.bias[:2] = 1.5 * torch.randn(2, generator=gen)
        mixture.load_state_dict(spatial_state_from_gaussian(mixture, gaussian.state_dict()))
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            want = gaussian(td.clone())
            got = mixture(td.clone())
        # the end point within a tenth of a pixel (the cells' clamps), the width and colour exactly
        torch.testing.assert_close(got["action"][:, :2], want["action"][:, :2], atol=2.5e-3, rtol=0)
        torch.testing.assert_close(got["action"][:, 2:], want["action"][:, 2:], atol=1e-5, rtol=0)
        # the most likely cell is next to the end point: its centre within 0.76 of its reach on an axis
        top = net.centre[got["logits"].argmax(-1)]
        assert bool(((top - want["action"][:, :2]).abs() < 0.76 * net.reach).all())
        # and every cell's width and colour scales are the Gaussian's
        scale = want["scale"][:, None, 2:].expand_as(got["scale"][..., 2:])
        torch.testing.assert_close(got["scale"][..., 2:], scale + 1e-3, atol=1e-5, rtol=1e-4)
        ends.append(want["action"][0, :2])
    ends = torch.stack(ends)
    assert float(ends.min()) < 0.15 and float(ends.max()) > 0.85


@pytest.mark.parametrize("branch", BRANCHES[:2], ids=["3x3-64", "1x1-32"])
def test_a_prior_mixture_learns_a_mode_the_gaussian_misses(branch):
    """Cloned on two alternating strokes, the mixture built around a Gaussian actor (and started as
    its policy, between the two) moves its deterministic stroke onto one of them."""
    from paint_rl.learn.spatial import spatial_state_from_gaussian

    data, _ = _two_strokes()
    torch.manual_seed(0)
    gaussian = make_actor(OBS)
    mixture = make_spatial_actor(OBS, prior=True, **branch)
    mixture.load_state_dict(spatial_state_from_gaussian(mixture, gaussian.state_dict()))
    share, action = _share_on_a_mode(mixture, data)
    assert share >= 0.6, (share, action)


def test_prior_state_refuses_what_it_cannot_map():
    from paint_rl.learn.spatial import spatial_state_from_gaussian

    plain = make_spatial_actor(OBS)
    with pytest.raises(ValueError, match="no base head"):
        spatial_state_from_gaussian(plain, make_actor(OBS).state_dict())
    mixture = make_spatial_actor(OBS, prior=True)
    fine, _ = make_models(OBS, fine=4)
    with pytest.raises(ValueError, match="not a weight"):
        spatial_state_from_gaussian(mixture, fine.state_dict())
    for bad in ({"mix_kernel": 2}, {"mix_kernel": 0}, {"mix_channels": -1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            make_spatial_actor(OBS, prior=True, **bad)


def test_the_branch_shape_is_part_of_the_checkpoint_signature(tmp_path, make_cfg):
    """A Gaussian checkpoint warm-starts a prior run with a narrow branch (the branch starts at zero,
    whatever its shape); that run's checkpoint reloads with its branch, and does not warm-start a run
    whose branch has another shape."""
    tiny = ["algo=search", "algo.search_proposals=4", "algo.search_uniform=2", "algo.search_batch_size=32"]
    first = tmp_path / "gaussian"
    run(make_cfg(first, *tiny, "algo.search_updates=1", "algo.total_frames=64"))
    narrow = ["model=spatial_prior", "model.mix_kernel=1", "model.mix_channels=8"]
    out = tmp_path / "narrow"
    run(make_cfg(out, *tiny, *narrow, "algo.search_updates=1", "algo.total_frames=64", f"algo.init={first}"))
    mixture, _, cfg = ckpt.load_policy(out)
    assert (cfg.model.mix_kernel, cfg.model.mix_channels) == (1, 8)
    net = mixture.module[0].module
    assert net.mix.kernel_size == (1, 1) and net.mix.out_channels == 8 and net.head.in_channels == 8
    with pytest.raises(ValueError, match="model.mix_kernel 1 != 3"):
        run(
            make_cfg(
                tmp_path / "wide", *tiny, "model=spatial_prior", "algo.total_frames=64", f"algo.init={out}"
            )
        )


def test_a_gaussian_checkpoint_warm_starts_a_prior_mixture_run(tmp_path, make_cfg):
    from paint_rl.learn.spatial import spatial_state_from_gaussian

    tiny = ["algo=search", "algo.search_proposals=4", "algo.search_uniform=2", "algo.search_batch_size=32"]
    first = tmp_path / "gaussian"
    run(make_cfg(first, *tiny, "algo.search_updates=2"))
    gaussian, critic0, _ = ckpt.load_policy(first)
    # no updates: the warm-started run's policy is the checkpoint's
    out = tmp_path / "prior"
    run(
        make_cfg(
            out,
            *tiny,
            "model=spatial_prior",
            "algo.search_updates=0",
            "algo.total_frames=64",
            f"algo.init={first}",
        )
    )
    mixture, critic, cfg = ckpt.load_policy(out)
    assert cfg.model.name == "spatial" and cfg.model.prior
    fresh = make_spatial_actor(OBS, prior=True)
    want = spatial_state_from_gaussian(fresh, gaussian.state_dict())
    for key in ("module.0.module.trunk.convs.0.weight", "module.0.module.base.weight"):
        assert torch.equal(mixture.state_dict()[key], want[key])
    assert all(torch.equal(v, critic0.state_dict()[k]) for k, v in critic.state_dict().items())
    # a spatial mixture without the prior has no Gaussian head to take
    with pytest.raises(ValueError, match="model.name"):
        run(
            make_cfg(tmp_path / "plain", *tiny, "model=spatial", "algo.total_frames=64", f"algo.init={first}")
        )


def _replayed_states(b: int, seed: int = 0) -> TensorDict:
    """Replay-buffer rows as gain ascent keeps them: observations of random canvases and targets."""
    from paint_rl.envs.observation import build_observation
    from tests.test_search_bc import _state

    canvas, target, position, g = _state(b, seed)
    return TensorDict(
        {
            "observation": build_observation(canvas, target, position),
            "canvas": canvas,
            "target": target,
            "position": position,
            "initial_loss": (canvas - target).square().mean((1, 2, 3))[:, None],
            "search_action": torch.rand(b, 6, generator=g),
        },
        batch_size=[b],
    )


def test_the_cell_choice_moves_the_deterministic_stroke_to_the_cell_that_gains_most():
    """``SearchCloneLoss(cell_weight=...)``: cross-entropy of the cell logits against the cell whose
    own mean stroke gains most, scored exactly; trained on it alone (the logits' weights only, so
    that the cells' strokes stay put), the most likely cell moves to the best one, and the
    deterministic stroke, that cell's mean, gains more."""
    from paint_rl.envs.sim import ActionDecoder
    from paint_rl.learn.gain import GainAscentLoss
    from paint_rl.learn.search_bc import SearchCloneLoss, score_actions

    torch.manual_seed(0)
    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    actor = make_spatial_actor(OBS)
    net = actor.module[0].module
    with torch.no_grad():  # cells' strokes that differ from state to state, as a trained head's do
        net.head.weight.normal_(0, 0.3)
    td = _replayed_states(8)
    loss_fn = SearchCloneLoss(actor, gain=GainAscentLoss(actor, decoder, weight=0.0), cell_weight=2.0)

    def cells():
        with torch.no_grad():
            logits, loc, _ = net(td["observation"])
            gains, _ = score_actions(
                td["canvas"], td["target"], td["position"], squash(loc), decoder, colors="own"
            )
        return logits, gains

    logits, gains = cells()
    out = loss_fn(td)
    best = gains.argmax(-1)
    want = torch.nn.functional.cross_entropy(logits, best)
    torch.testing.assert_close(out["loss_cell"].detach(), 2.0 * want, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["cell_agree"], (logits.argmax(-1) == best).float().mean())
    assert float(out["cell_agree"]) <= 0.25
    chosen = gains.gather(1, logits.argmax(-1, keepdim=True)).mean()

    for p in actor.parameters():
        p.requires_grad_(False)
    net.head.weight.requires_grad_(True)
    logit_row = torch.zeros_like(net.head.weight)
    logit_row[0] = 1.0
    net.head.weight.register_hook(lambda grad: grad * logit_row)
    opt = torch.optim.Adam([net.head.weight], lr=3e-2)
    for _ in range(60):
        opt.zero_grad()
        loss_fn(td)["loss_cell"].backward()
        opt.step()
    after_logits, after_gains = cells()
    torch.testing.assert_close(after_gains, gains)  # the cells' strokes did not move
    out = loss_fn(td)
    assert float(out["cell_agree"]) >= 0.5 and float(out["loss_cell"]) < 0.75 * float(2.0 * want)
    after = gains.gather(1, after_logits.argmax(-1, keepdim=True)).mean()
    assert after > chosen, (float(after), float(chosen))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        det = actor(td.select("observation").clone())["action"]
    scored = score_actions(td["canvas"], td["target"], td["position"], det[:, None], decoder, colors="own")[0]
    torch.testing.assert_close(scored[:, 0], gains.gather(1, after_logits.argmax(-1, keepdim=True))[:, 0])


def test_the_cell_choice_refuses_what_has_no_cells_or_no_canvases():
    from paint_rl.envs.sim import ActionDecoder
    from paint_rl.learn.gain import GainAscentLoss
    from paint_rl.learn.search_bc import SearchCloneLoss

    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    with pytest.raises(ValueError, match="gain-ascent loss"):
        SearchCloneLoss(make_spatial_actor(OBS), cell_weight=1.0)
    with pytest.raises(ValueError, match="cell_weight"):
        actor = make_spatial_actor(OBS)
        SearchCloneLoss(actor, gain=GainAscentLoss(actor, decoder), cell_weight=-1.0)
    gaussian = make_actor(OBS)
    loss_fn = SearchCloneLoss(gaussian, gain=GainAscentLoss(gaussian, decoder), cell_weight=1.0)
    with pytest.raises(ValueError, match="spatial mixture"):
        loss_fn(_replayed_states(2))


def test_search_scheme_with_the_cell_choice_end_to_end(tmp_path, make_cfg):
    out = tmp_path / "cells"
    tiny = ["algo=search", "model=spatial_prior", "algo.search_proposals=4", "algo.search_uniform=2"]
    cells = ["algo.search_gain_weight=1", "algo.search_cell_weight=1"]
    metrics = run(make_cfg(out, *tiny, *cells, "algo.search_batch_size=32", "algo.search_updates=2"))
    assert metrics["frames"] == 256
    rows = (out / "logs" / "scalars" / "train" / "cell_agree.csv").read_text().strip().splitlines()
    agree = [float(r.split(",")[1]) for r in rows]
    assert len(agree) == 4 and all(0.0 <= a <= 1.0 for a in agree)
    rows = (out / "logs" / "scalars" / "train" / "cell_loss.csv").read_text().strip().splitlines()
    assert len(rows) == 4 and all(float(r.split(",")[1]) > 0 for r in rows)


def test_the_selection_head_chooses_the_deterministic_cell_and_nothing_else():
    """``pick=8``: a zero-started head whose scores (the cell logits plus its own) choose the
    deterministic action's cell; sampling and the log-density read the logits only."""
    torch.manual_seed(0)
    plain = make_spatial_actor(OBS, prior=True, mix_channels=8)
    picked = make_spatial_actor(OBS, prior=True, mix_channels=8, pick=8)
    missing = picked.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert missing and all(k.startswith("module.0.module.pick.") for k in missing)
    for actor in (plain, picked):
        with torch.no_grad():
            actor.module[0].module.head.weight.normal_(0, 0.3)
    picked.module[0].module.head.load_state_dict(plain.module[0].module.head.state_dict())
    obs = torch.rand(6, *OBS)
    td = TensorDict({"observation": obs}, [6])
    dist0, dist1 = plain.get_dist(td.clone()), picked.get_dist(td.clone())
    torch.testing.assert_close(dist1.deterministic_sample, dist0.deterministic_sample)  # a zero head
    net = picked.module[0].module
    with torch.no_grad():
        net.pick.out.weight.normal_(0, 5.0)
    dist1 = picked.get_dist(td.clone())
    assert torch.equal(dist1.pick.argmax(-1), dist1.chosen)
    assert not torch.equal(dist1.chosen, dist1.logits.argmax(-1))
    want = squash(dist1.loc.gather(1, dist1.chosen[:, None, None].expand(6, 1, 6))[:, 0])
    torch.testing.assert_close(dist1.deterministic_sample, want)
    torch.testing.assert_close(
        mixture_proposals(dist1.logits, dist1.loc, dist1.scale, 3, pick=dist1.pick)[:, 0], want
    )
    torch.testing.assert_close(actor_proposals(picked, obs, 3)[:, 0], want)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        torch.testing.assert_close(picked(td.clone())["action"], want)
    # the head does not touch the distribution itself
    torch.testing.assert_close(dist1.logits, dist0.logits)
    value = torch.rand(6, 6)
    torch.testing.assert_close(dist1.log_prob(value), dist0.log_prob(value))
    with pytest.raises(ValueError, match="pick"):
        SpatialMixture(dist1.logits, dist1.loc, dist1.scale, pick=dist1.pick[:, :3])


def test_the_heads_on_kept_features_are_the_forward_pass():
    """``heads(*features(x))`` (what ``bench/pick_fit.py`` records from one trunk pass) is ``forward(x)``,
    with and without the selection head, for a flat and a nested batch."""
    torch.manual_seed(0)
    for pick in (0, 8):
        net = make_spatial_actor(OBS, prior=True, mix_channels=8, pick=pick).module[0].module
        with torch.no_grad():
            net.head.weight.normal_(0, 0.3)
            if pick:
                net.pick.out.weight.normal_(0, 1.0)
            obs = torch.rand(2, 3, *OBS)
            want = net(obs)
            flat = net.heads(*net.features(obs.reshape(6, *OBS)))
            nested = net.heads(*net.features(obs.reshape(6, *OBS)), batch=(2, 3))
        assert len(want) == (4 if pick else 3)
        for w, f, n in zip(want, flat, nested, strict=True):
            assert f.shape[0] == 6 and n.shape[:2] == (2, 3)
            torch.testing.assert_close(n, w, rtol=0, atol=0)
            torch.testing.assert_close(f, w.reshape(6, *w.shape[2:]), rtol=0, atol=0)


def _cell_loss(actor, temperature=0.0, weight=1.0):
    from paint_rl.envs.sim import ActionDecoder
    from paint_rl.learn.gain import GainAscentLoss
    from paint_rl.learn.search_bc import SearchCloneLoss

    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    gain = GainAscentLoss(actor, decoder, weight=0.0)
    return SearchCloneLoss(actor, gain=gain, cell_weight=weight, cell_temperature=temperature), decoder


def test_the_soft_cell_target_weights_the_cells_by_their_standardised_gains():
    from paint_rl.learn.search_bc import score_actions

    torch.manual_seed(0)
    actor = make_spatial_actor(OBS, pick=8)
    net = actor.module[0].module
    with torch.no_grad():
        net.head.weight.normal_(0, 0.3)
        net.pick.out.weight.normal_(0, 0.3)
    td = _replayed_states(8)
    loss_fn, decoder = _cell_loss(actor, temperature=0.5, weight=3.0)
    out = loss_fn(td)
    with torch.no_grad():
        logits, loc, _, pick = net(td["observation"])
        gains, _ = score_actions(
            td["canvas"], td["target"], td["position"], squash(loc), decoder, colors="own"
        )
    z = (gains - gains.mean(-1, keepdim=True)) / gains.std(-1, keepdim=True)
    target = torch.softmax(z / 0.5, -1)
    want = -(target * torch.log_softmax(pick, -1)).sum(-1).mean()
    torch.testing.assert_close(out["loss_cell"].detach(), 3.0 * want, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out["cell_agree"], (pick.argmax(-1) == gains.argmax(-1)).float().mean())
    # the logits of a picking actor get no gradient from the cell term: it trains the head (and the
    # layers below it) only
    out["loss_cell"].backward()
    assert net.pick.out.weight.grad.abs().sum() > 0
    assert net.head.weight.grad is None or net.head.weight.grad.abs().sum() == 0
    with pytest.raises(ValueError, match="cell_temperature"):
        _cell_loss(actor, temperature=-1.0)


def test_the_selection_head_learns_the_cell_that_gains_most():
    """Trained on the cell term alone (the selection head only), the chosen cell moves to the best
    one while the cells' strokes and logits stay put."""
    from paint_rl.learn.search_bc import score_actions

    torch.manual_seed(0)
    actor = make_spatial_actor(OBS, pick=8)
    net = actor.module[0].module
    with torch.no_grad():
        net.head.weight.normal_(0, 0.3)
    td = _replayed_states(8)
    loss_fn, decoder = _cell_loss(actor, temperature=0.1)

    def cells():
        with torch.no_grad():
            logits, loc, _, pick = net(td["observation"])
            gains, _ = score_actions(
                td["canvas"], td["target"], td["position"], squash(loc), decoder, colors="own"
            )
        return logits, pick, gains

    logits, pick, gains = cells()
    assert float(loss_fn(td)["cell_agree"]) <= 0.25
    for p in actor.parameters():
        p.requires_grad_(False)
    net.pick.requires_grad_(True)
    opt = torch.optim.Adam(net.pick.parameters(), lr=3e-2)
    for _ in range(200):
        opt.zero_grad()
        loss_fn(td)["loss_cell"].backward()
        opt.step()
    after_logits, after_pick, after_gains = cells()
    torch.testing.assert_close(after_gains, gains)
    torch.testing.assert_close(after_logits, logits)
    assert float(loss_fn(td)["cell_agree"]) >= 0.5
    before = gains.gather(1, pick.argmax(-1, keepdim=True)).mean()
    after = gains.gather(1, after_pick.argmax(-1, keepdim=True)).mean()
    assert after > before, (float(after), float(before))


def test_a_mixture_checkpoint_warm_starts_a_run_with_a_selection_head(tmp_path, make_cfg):
    """A spatial checkpoint without the head warm-starts ``model.pick=8`` (the head starts at zero,
    so the deterministic policy is the checkpoint's); the new run's checkpoint reloads with it, and
    ``model.pick`` needs the spatial actor."""
    tiny = ["algo=search", "model=spatial_prior", "algo.search_proposals=4", "algo.search_uniform=2"]
    tiny += ["algo.search_batch_size=32", "algo.total_frames=64"]
    first = tmp_path / "mixture"
    run(make_cfg(first, *tiny, "algo.search_updates=1"))
    out = tmp_path / "picked"
    run(make_cfg(out, *tiny, "model.pick=8", "algo.search_updates=0", f"algo.init={first}"))
    before, _, _ = ckpt.load_policy(first)
    after, _, cfg = ckpt.load_policy(out)
    assert cfg.model.pick == 8 and after.module[0].module.pick.out.in_channels == 8
    obs = torch.rand(5, *OBS)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        a0 = before(TensorDict({"observation": obs}, [5]))["action"]
        a1 = after(TensorDict({"observation": obs}, [5]))["action"]
    torch.testing.assert_close(a1, a0)
    trained = tmp_path / "trained"
    cells = ["algo.search_gain_weight=1", "algo.search_cell_weight=1", "algo.search_cell_temperature=0.5"]
    metrics = run(
        make_cfg(trained, *tiny, "model.pick=8", *cells, "algo.search_updates=2", f"algo.init={out}")
    )
    assert metrics["frames"] >= 64
    rows = (trained / "logs" / "scalars" / "train" / "cell_loss.csv").read_text().strip().splitlines()
    assert rows and all(float(r.split(",")[1]) > 0 for r in rows)
    with pytest.raises(ValueError, match="model.pick"):
        run(make_cfg(tmp_path / "cnn", "algo=search", "model.pick=8", "algo.total_frames=64"))
