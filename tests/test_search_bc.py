# ruff: noqa: F811  (the fixtures imported from test_train are redefined as arguments)
"""Search-improved cloning (paint_rl.learn.search_bc): exact scoring, proposals, the loss, the scheme."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from paint_rl.envs.painting_env import make_env
from paint_rl.envs.sim import ActionDecoder, l2_loss
from paint_rl.learn.search_bc import (
    SearchCloneLoss,
    SearchPolicy,
    actor_params,
    near_best,
    policy_loc_scale,
    policy_proposals,
    proposal_policy,
    score_actions,
    standard_noise,
)
from paint_rl.render.raster import render_strokes
from paint_rl.train.run import run
from tests.ssl_models import tiny_actor, tiny_critic
from tests.test_train import image_dir, make_cfg  # noqa: F401  (fixtures)


def _state(b: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    canvas = torch.rand(b, 3, 41, 41, generator=g)
    target = torch.rand(b, 3, 41, 41, generator=g)
    position = torch.rand(b, 2, generator=g) * 40
    return canvas, target, position, g


@pytest.mark.parametrize("colors", ["own", "optimal", "both"])
def test_scores_are_the_exact_rendered_loss_decrease(colors):
    canvas, target, position, g = _state(4)
    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    actions = torch.rand(4, 5, 6, generator=g)
    gains, scored = score_actions(canvas, target, position, actions, decoder, colors=colors)
    assert gains.shape == (4, 5) and scored.shape == (4, 5, 6)
    assert torch.equal(scored[..., :3], actions[..., :3])  # only the colours may change
    if colors == "own":
        assert torch.equal(scored, actions)
    for j in range(5):
        p0, p1, width, color = decoder(position, scored[:, j])
        painted = render_strokes(canvas, p0, p1, width, color, 1.0)
        exact = (l2_loss(canvas, target) - l2_loss(painted, target))[:, 0]
        torch.testing.assert_close(gains[:, j], exact, atol=1e-6, rtol=1e-4)


def test_both_colours_are_never_worse_than_either():
    canvas, target, position, g = _state(6, seed=1)
    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    actions = torch.rand(6, 8, 6, generator=g)
    own = score_actions(canvas, target, position, actions, decoder, colors="own")[0]
    opt = score_actions(canvas, target, position, actions, decoder, colors="optimal")[0]
    both = score_actions(canvas, target, position, actions, decoder, colors="both")[0]
    assert torch.all(both >= torch.maximum(own, opt) - 1e-7)
    assert torch.all(opt >= own - 1e-6)  # the least-squares colour is optimal for the coverage


@pytest.mark.parametrize("spatial", [False, True])
def test_actor_params_calls_the_network_directly_with_the_same_values(spatial):
    """The project's actors run their parameter network without TensorDicts (the painter's hot path):
    the same ``loc``, ``scale`` (and ``logits``) as TorchRL's ``get_dist_params``."""
    from paint_rl.learn.models import make_actor
    from paint_rl.learn.search_bc import _params_net
    from paint_rl.learn.spatial import make_spatial_actor

    torch.manual_seed(0)
    actor = make_spatial_actor((12, 41, 41)) if spatial else make_actor((12, 41, 41))
    assert _params_net(actor) is not None
    obs = torch.rand(5, 12, 41, 41)
    with torch.no_grad():
        direct = actor_params(actor, obs)
        reference = actor.get_dist_params(TensorDict(observation=obs, batch_size=[5]))
    keys = ["loc", "logits", "scale"] if spatial else ["loc", "scale"]
    assert sorted(direct.keys()) == keys
    for key in keys:
        torch.testing.assert_close(direct[key], reference[key], rtol=0, atol=0)


def test_actor_params_of_another_actor_goes_through_torchrl():
    """An actor the direct path does not recognise still gets its parameters, through ``get_dist_params``."""
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.modules import ProbabilisticActor, TanhNormal

    from paint_rl.learn.search_bc import _params_net

    net = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(12 * 41 * 41, 12))
    split = TensorDictModule(lambda x: x.chunk(2, -1), in_keys=["h"], out_keys=["loc", "raw"])
    scale = TensorDictModule(
        lambda r: torch.nn.functional.softplus(r) + 1e-3, in_keys=["raw"], out_keys=["scale"]
    )
    body = TensorDictSequential(TensorDictModule(net, in_keys=["observation"], out_keys=["h"]), split, scale)
    actor = ProbabilisticActor(body, in_keys=["loc", "scale"], distribution_class=TanhNormal)
    assert _params_net(actor) is None
    params = actor_params(actor, torch.rand(3, 12, 41, 41))
    assert params["loc"].shape == (3, 6) and bool((params["scale"] > 0).all())


def test_proposals_start_with_the_deterministic_action():
    actor = tiny_actor()
    obs = torch.rand(5, 12, 41, 41)
    loc, scale = policy_loc_scale(actor, obs)
    cand = policy_proposals(loc, scale, 7, torch.Generator().manual_seed(0))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        mode = actor(TensorDict(observation=obs, batch_size=[5]))["action"]
    assert cand.shape == (5, 7, 6)
    torch.testing.assert_close(cand[:, 0], mode)
    assert (cand[:, 1:] - cand[:, :1]).abs().amax() > 1e-3  # the samples differ from the mean
    assert bool(((cand >= 0) & (cand <= 1)).all())
    again = policy_proposals(loc, scale, 7, torch.Generator().manual_seed(0))
    assert torch.equal(cand, again)  # seeded


def test_orthogonal_noise_comes_in_antithetic_pairs_of_orthonormal_directions():
    g = torch.Generator().manual_seed(1)
    z = standard_noise(50, 7, 6, g, sampling="orthogonal")
    assert z.shape == (50, 7, 6)
    torch.testing.assert_close(z[:, 4:], -z[:, :3])  # pairs (z, -z); the fourth's negation dropped
    dirs = z[:, :4] / z[:, :4].norm(dim=-1, keepdim=True)
    torch.testing.assert_close(dirs @ dirs.transpose(1, 2), torch.eye(4).expand(50, 4, 4), atol=1e-5, rtol=0)
    # more directions than dimensions: orthonormal within each block of 6
    wide = standard_noise(3, 15, 6, g, sampling="orthogonal")
    assert wide.shape == (3, 15, 6)
    block = wide[:, :6] / wide[:, :6].norm(dim=-1, keepdim=True)
    torch.testing.assert_close(block @ block.transpose(1, 2), torch.eye(6).expand(3, 6, 6), atol=1e-5, rtol=0)
    torch.testing.assert_close(wide[:, 8:], -wide[:, :7])
    again = standard_noise(50, 7, 6, torch.Generator().manual_seed(1), sampling="orthogonal")
    assert torch.equal(z, again)  # seeded
    with pytest.raises(ValueError, match="sampling"):
        standard_noise(2, 3, 6, sampling="halton")


def test_orthogonal_noise_is_standard_normal_draw_by_draw():
    """Each draw, the unpaired one included, is marginally N(0, I): with QR's own column signs the
    unpaired draw's mean reaches 0.8 in one coordinate (measured), so the signs are randomised."""
    z = standard_noise(20000, 7, 6, torch.Generator().manual_seed(0), sampling="orthogonal")
    assert float(z.mean(0).abs().max()) < 0.05  # 7 x 6 means, standard error 0.007
    assert float((z.var(0) - 1).abs().max()) < 0.06
    radius = z.norm(dim=-1)
    iid = standard_noise(20000, 7, 6, torch.Generator().manual_seed(0)).norm(dim=-1)
    assert abs(float(radius.mean() - iid.mean())) < 0.02  # chi(6) radii, as an independent draw's


def test_proposals_draw_orthogonal_samples_around_the_mean():
    loc = torch.linspace(-0.5, 0.5, 30).reshape(5, 6)
    scale = torch.linspace(0.05, 0.3, 30).reshape(5, 6)
    iid = policy_proposals(loc, scale, 8, torch.Generator().manual_seed(0))
    ortho = policy_proposals(loc, scale, 8, torch.Generator().manual_seed(0), sampling="orthogonal")
    torch.testing.assert_close(ortho[:, 0], iid[:, 0])  # the mean first, either way
    pre = torch.atanh((2 * ortho - 1).clamp(-1 + 1e-6, 1 - 1e-6))  # back to logit space
    step = (pre[:, 1:] - pre[:, :1]) / scale.unsqueeze(1)
    torch.testing.assert_close(step[:, 4:], -step[:, :3], atol=1e-3, rtol=1e-3)  # antithetic pairs
    assert not torch.allclose(iid, ortho)


def test_searched_actions_beat_the_policy_mean_in_the_env():
    """The searched stroke's env reward is at least the mean action's, and larger on most canvases."""
    env = make_env(32, references="builtin", n_patches=64, start="image", seed=3)
    policy = SearchPolicy.from_env(tiny_actor(), env, proposals=8, uniform=8, explore=1.0, seed=0)
    td = policy(env.reset())
    rewards = {}
    for key in ("search_action", "mean"):
        step = td.clone()
        if key == "mean":
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                step["action"] = policy.actor(step.select("observation").clone())["action"]
        else:
            step["action"] = td["search_action"]
        rewards[key] = env.step(step)["next", "reward"][:, 0]
    assert torch.all(rewards["search_action"] >= rewards["mean"] - 1e-6)
    assert (rewards["search_action"] > rewards["mean"]).float().mean() > 0.9
    assert torch.all(td["search_gain"] >= td["mean_gain"] - 1e-7)
    assert torch.equal(td["action"], td["search_action"])  # explore=1: the searched stroke is painted


def test_explore_mixes_searched_and_mean_actions():
    env = make_env(64, references="builtin", n_patches=64, seed=0)
    policy = SearchPolicy.from_env(tiny_actor(), env, proposals=4, uniform=4, explore=0.5, seed=0)
    td = policy(env.reset())
    searched = (td["action"] == td["search_action"]).all(-1).float().mean()
    assert 0.2 < float(searched) < 0.8


def strong_critic_case():
    """An env of 8 canvases after reset, a tiny actor and a tiny critic that strongly prefers some
    next states."""
    env = make_env(8, references="builtin", n_patches=64, seed=0)
    actor, critic = tiny_actor(), tiny_critic()
    with torch.no_grad():
        critic.module[-1].weight.mul_(1e3)
    return env, env.reset(), actor, critic


def test_value_weight_adds_the_critic_of_the_next_state():
    env, td, actor, critic = strong_critic_case()
    plain = SearchPolicy.from_env(actor, env, proposals=4, uniform=12, explore=1.0, seed=0)
    valued = SearchPolicy.from_env(
        actor, env, proposals=4, uniform=12, explore=1.0, seed=0, critic=critic, value_weight=1.0
    )
    a, b = plain(td.clone()), valued(td.clone())
    assert torch.all(a["search_gain"] >= b["search_gain"] - 1e-7)  # the plain search maximises the gain
    assert not torch.equal(a["search_action"], b["search_action"])


def test_search_clone_loss_keys_scalars_and_gradients():
    actor, critic = tiny_actor(), tiny_critic()
    loss = SearchCloneLoss(actor, critic)
    g = torch.Generator().manual_seed(0)
    batch = TensorDict(
        observation=torch.rand(16, 12, 41, 41, generator=g),
        search_action=torch.rand(16, 6, generator=g),
        value_target=torch.rand(16, 1, generator=g),
        batch_size=[16],
    )
    out = loss(batch)
    assert set(out.keys()) == {"loss_bc", "loss_value"}
    assert out["loss_bc"].shape == () and out["loss_value"].shape == ()
    (out["loss_bc"] + out["loss_value"]).backward()
    for net in (actor, critic):
        grads = [p.grad for p in net.parameters()]
        assert all(g is not None and torch.isfinite(g).all() for g in grads)
        assert any(g.abs().sum() > 0 for g in grads)
    # the demonstrated action is the searched one, not whatever sits at "action"
    other = batch.clone()
    other["action"] = torch.full((16, 6), 0.5)
    torch.testing.assert_close(loss(other)["loss_bc"], out["loss_bc"])
    # cloning moves the deterministic action towards the searched one
    opt = torch.optim.Adam(actor.parameters(), lr=3e-3)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        before = (actor(batch.select("observation").clone())["action"] - batch["search_action"]).abs().mean()
    for _ in range(60):
        opt.zero_grad()
        SearchCloneLoss(actor, None)(batch)["loss_bc"].backward()
        opt.step()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        after = (actor(batch.select("observation").clone())["action"] - batch["search_action"]).abs().mean()
    assert after < 0.7 * before


def test_proposal_policy_k1_is_the_actor():
    actor = tiny_actor()
    assert proposal_policy(actor, 1) is actor
    pol = proposal_policy(actor, 4, env_kwargs={"width_range": (1.0, 12.0), "alpha": 1.0, "brush": "round"})
    assert isinstance(pol, SearchPolicy) and pol.uniform == 0 and pol.explore == 1.0
    with pytest.raises(ValueError):
        proposal_policy(actor, 0)


def test_proposal_policy_with_a_critic_looks_one_stroke_ahead():
    _, td, actor, critic = strong_critic_case()
    plain = proposal_policy(actor, 8, seed=0)
    ahead = proposal_policy(actor, 8, seed=0, critic=critic, value_weight=1.0, gamma=0.9)
    assert ahead.critic is critic and ahead.value_weight == 1.0 and ahead.gamma == 0.9
    a, b = plain(td.clone()), ahead(td.clone())
    assert torch.all(a["search_gain"] >= b["search_gain"] - 1e-7)  # the gain alone maximises the gain
    assert not torch.equal(a["action"], b["action"])
    with pytest.raises(ValueError, match="retries"):  # a critic's ranking has nothing to retry on
        proposal_policy(actor, 8, critic=critic, value_weight=1.0, retries=3)


SEARCH_TINY = [
    "algo=search",
    "algo.search_proposals=4",
    "algo.search_uniform=4",
    "algo.search_updates=2",
    "algo.search_batch_size=32",
    "algo.search_buffer=256",
]


def _csv_rows(out, name):
    return (out / "logs" / "scalars" / f"{name}.csv").read_text().strip().splitlines()


def test_search_scheme_end_to_end_through_hydra(tmp_path, make_cfg):
    out = tmp_path / "search"
    metrics = run(make_cfg(out, *SEARCH_TINY))
    assert metrics["iteration"] == 4  # 256 frames / 64 per iteration
    assert metrics["frames"] == 256
    assert "eval/benchmark2/score" in metrics
    gains = [float(r.split(",")[1]) for r in _csv_rows(out, "train/search_gain")]
    means = [float(r.split(",")[1]) for r in _csv_rows(out, "train/mean_gain")]
    assert len(gains) == 4 and all(g >= m for g, m in zip(gains, means, strict=True))
    assert _csv_rows(out, "train/bc_loss") and _csv_rows(out, "train/value_loss")
    data = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert data["frames"] == 256


def test_the_training_search_draws_as_algo_search_sampling_says(tmp_path, make_cfg, monkeypatch):
    import paint_rl.learn.search_bc as search_bc

    seen = set()
    original = search_bc.standard_noise

    def spy(*args, sampling="iid", **kwargs):
        seen.add(sampling)
        return original(*args, sampling=sampling, **kwargs)

    monkeypatch.setattr(search_bc, "standard_noise", spy)
    run(make_cfg(tmp_path / "o", *SEARCH_TINY, "algo.total_frames=64", "algo.search_sampling=orthogonal"))
    assert seen == {"orthogonal"}
    seen.clear()
    run(make_cfg(tmp_path / "i", *SEARCH_TINY, "algo.total_frames=64"))  # the default: independent draws
    assert seen == {"iid"}
    with pytest.raises(ValueError, match="sampling"):
        run(make_cfg(tmp_path / "bad", *SEARCH_TINY, "algo.total_frames=64", "algo.search_sampling=sobol"))


def test_search_after_ssl_then_ppo_and_from_a_checkpoint(tmp_path, make_cfg):
    first = tmp_path / "first"
    run(make_cfg(first, *SEARCH_TINY, "algo.total_frames=64"))
    out = tmp_path / "composed"
    ssl = ["algo.ssl_episodes=8", "algo.ssl_num_envs=8", "algo.ssl_max_steps=3", "algo.ssl_epochs=1"]
    cfg = make_cfg(out, *SEARCH_TINY, *ssl, "algo.ssl_first=1", "algo.ppo_after=128", f"algo.init={first}")
    metrics = run(cfg)
    assert [float(r.split(",")[1]) for r in _csv_rows(out, "ssl/round")] == [0.0]
    assert len(_csv_rows(out, "train/search_gain")) >= 1  # the search phase ran
    assert _csv_rows(out, "train/loss_objective")  # then PPO
    assert metrics["frames"] >= 256


def test_search_lr_anneals_to_its_end_value(tmp_path, make_cfg):
    out = tmp_path / "anneal"
    run(make_cfg(out, *SEARCH_TINY, "algo.search_lr=1e-3", "algo.search_lr_end=1e-4"))
    lrs = [float(r.split(",")[1]) for r in _csv_rows(out, "train/lr")]
    # 4 iterations of 64 frames: the rate set before each collected batch, 0 / 4 ... 3 / 4 of the way
    assert lrs == pytest.approx([1e-3, 1e-3 - 0.25 * 9e-4, 1e-3 - 0.5 * 9e-4, 1e-3 - 0.75 * 9e-4])


def test_annealed_lr_follows_the_frames_or_the_deadline():
    import time
    from types import SimpleNamespace

    from paint_rl.train.search import annealed_lr

    now = time.monotonic()
    state = SimpleNamespace(frames=150, deadline=None)
    assert annealed_lr(1.0, 0.0, state, (100, now), 100) == pytest.approx(0.5)
    state.frames = 500  # past the phase's frames: stays at the end value
    assert annealed_lr(1.0, 0.0, state, (100, now), 100) == 0.0
    state = SimpleNamespace(frames=100, deadline=now + 10.0)  # half the time gone, no frames yet
    assert annealed_lr(1.0, 0.0, state, (100, now - 10.0), 100) == pytest.approx(0.5, abs=1e-3)
    state.deadline = now + 30.0  # a quarter of the time from begin to the deadline has passed
    assert annealed_lr(1.0, 0.0, state, (100, now - 10.0), 100) == pytest.approx(0.75, abs=1e-3)


def test_a_resumed_search_run_continues_its_learning_rate_schedule(tmp_path, monkeypatch, make_cfg):
    from paint_rl.train.run import Run

    class Killed(Exception):
        pass

    original = Run.on_iteration

    def stop_after_two(self, state, metrics):
        original(self, state, metrics)
        if state.iteration == 2:
            raise Killed

    anneal = ["algo.search_lr=1e-3", "algo.search_lr_end=1e-4", "eval.every=0", "eval.at_start=false"]
    monkeypatch.setattr(Run, "on_iteration", stop_after_two)
    with pytest.raises(Killed):
        run(make_cfg(tmp_path / "first", *SEARCH_TINY, *anneal))
    monkeypatch.undo()
    run(make_cfg(tmp_path / "second", *SEARCH_TINY, *anneal, f"resume={tmp_path / 'first'}"))
    lrs = [float(r.split(",")[1]) for r in _csv_rows(tmp_path / "second", "train/lr")]
    # the last two of the four iterations: half and three quarters of the way, not a fresh start
    assert lrs == pytest.approx([1e-3 - 0.5 * 9e-4, 1e-3 - 0.75 * 9e-4])


def test_near_best_keeps_the_target_on_the_policys_side_among_nearly_best_strokes():
    mean = torch.tensor([[0.2, 0.2, 0.5, 0.5, 0.5, 0.5]])
    far = torch.tensor([0.9, 0.9, 0.5, 0.1, 0.1, 0.1])  # the best, far from the policy
    close = torch.tensor([0.25, 0.2, 0.5, 0.9, 0.9, 0.9])  # 95 % of the best, next to it
    poor = torch.tensor([0.2, 0.2, 0.5, 0.3, 0.3, 0.3])  # the nearest, but only half the best
    actions = torch.stack([far, close, poor])[None]
    scores = torch.tensor([[1.0, 0.95, 0.5]])
    assert int(near_best(scores, actions, mean, 0.0)[1]) == 0  # near = 0: the best
    picked, index = near_best(scores, actions, mean, 0.1)
    assert int(index) == 1 and torch.equal(picked[0], close)
    assert int(near_best(scores, actions, mean, 0.6)[1]) == 2  # half the best is now near enough
    # negative scores: "within 10 %" is measured on the magnitude
    assert int(near_best(torch.tensor([[-0.5, -0.52, -1.0]]), actions, mean, 0.1)[1]) == 1
    with pytest.raises(ValueError, match="near"):
        near_best(scores, actions, mean, -0.1)


def test_search_policy_with_near_clones_a_nearly_best_stroke():
    env = make_env(32, references="builtin", n_patches=64, start="image", seed=3)
    actor = tiny_actor()
    td = env.reset()
    best = SearchPolicy.from_env(actor, env, proposals=8, uniform=8, explore=1.0, seed=0)(td.clone())
    near = SearchPolicy.from_env(actor, env, proposals=8, uniform=8, explore=1.0, seed=0, near=0.5)(
        td.clone()
    )
    b, n = best["search_gain"], near["search_gain"]
    assert torch.all(n >= b - 0.5 * b.abs() - 1e-7) and torch.all(n <= b + 1e-7)
    assert bool((n < b).any())  # some rows took a nearly best stroke closer to the policy


def test_a_fine_trunk_warm_starts_from_a_checkpoint_without_one(tmp_path, make_cfg):
    from paint_rl.train.checkpoint import load_policy

    first = tmp_path / "first"
    run(make_cfg(first, *SEARCH_TINY, "algo.total_frames=64"))
    out = tmp_path / "fine"
    run(make_cfg(out, *SEARCH_TINY, "algo.total_frames=64", "model.fine_channels=4", f"algo.init={first}"))
    actor, _, cfg = load_policy(out)
    assert cfg.model.fine_channels == 4
    assert any(".fine." in k for k in actor.state_dict())
    with pytest.raises(ValueError, match="fine_channels"):  # the branch cannot be dropped again
        run(make_cfg(tmp_path / "back", *SEARCH_TINY, "algo.total_frames=64", f"algo.init={out}"))
