"""PaintingEnv: specs, determinism, partial resets, rewards, episode ends, start modes, bad input."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from paint_rl.envs.data import PatchBank
from paint_rl.envs.painting_env import PaintingEnv, make_env
from paint_rl.envs.sim import CHANNEL_ORDERS, MIN_INITIAL_LOSS, augment_patches, dihedral_indices, l2_loss
from paint_rl.render.raster import render_strokes

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def actions(env, steps, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(steps, *env.batch_size, 6, generator=g).to(env.device)


def play(env, acts):
    """Step through ``acts`` without auto-reset; returns the stacked ``"next"`` tensordicts."""
    td = env.reset()
    out = []
    for a in acts:
        td["action"] = a
        td = env.step(td)
        out.append(td["next"].clone())
        td = step_mdp(td)
    return torch.stack(out, dim=1)


@pytest.mark.parametrize("b", [1, 7, 64])
def test_check_env_specs(bank, b):
    check_env_specs(PaintingEnv(b, references=bank, seed=0))
    check_env_specs(make_env(b, references=bank, seed=0, start="image", critic_condition=True))


@pytest.mark.parametrize("device", DEVICES)
def test_everything_lives_on_the_device(bank, device):
    env = make_env(4, references=bank, seed=0, device=device, start="image")
    assert env.base_env.rng.device.type == torch.device(device).type
    td = env.rollout(3)
    for key, value in td.items(include_nested=True, leaves_only=True):
        assert value.device.type == torch.device(device).type, key
    check_env_specs(env)


def test_same_seed_same_trajectory(bank):
    kw = dict(references=bank, start="image", critic_condition=True)
    a, b, c = (make_env(5, seed=s, **kw) for s in (3, 3, 4))
    acts = actions(a, 12)
    ta, tb, tc = play(a, acts), play(b, acts), play(c, acts)
    assert (ta == tb).all()
    assert not torch.equal(ta["target"], tc["target"])
    # Re-seeding an env replays it; rollouts with auto-reset are deterministic too.
    a.set_seed(3)
    assert (play(a, acts) == ta).all()
    a, b = (make_env(5, seed=s, max_steps=6, **kw) for s in (7, 7))
    torch.manual_seed(0)
    ra = a.rollout(15, break_when_any_done=False)
    torch.manual_seed(0)
    rb = b.rollout(15, break_when_any_done=False)
    assert (ra == rb).all()


def test_partial_reset_changes_only_selected_rows(bank):
    env = make_env(6, references=bank, seed=1)
    td = env.reset()
    for a in actions(env, 3):
        td["action"] = a
        td = step_mdp(env.step(td))
    before = td.clone()
    mask = torch.tensor([True, False, True, False, False, True])
    td["_reset"] = mask[:, None]
    after = env.reset(td.clone())
    keep, new = ~mask, mask
    for key in ("canvas", "target", "position", "step_count", "initial_loss", "loss", "observation"):
        assert torch.equal(after[key][keep], before[key][keep]), key
    assert (after["step_count"][new] == 0).all()
    assert (before["step_count"][new] == 3).all()
    assert not torch.equal(after["target"][new], before["target"][new])
    assert torch.allclose(after["loss"][new], l2_loss(after["canvas"][new], after["target"][new]))
    assert (after["canvas"][new] == 1.0).all()  # blank start


def test_auto_reset_resets_only_finished_rows(bank):
    env = make_env(8, references=bank, seed=2, critic_condition=True, t_min=1, max_steps=30)
    td = env.reset()
    acts = actions(env, 30, seed=5)
    for a in acts:
        td["action"] = a
        stepped, nxt = env.step_and_maybe_reset(td)
        done = stepped["next", "done"][:, 0]
        if done.any() and not done.all():
            ended = done
            break
        td = nxt
    else:
        pytest.fail("no step ended some but not all episodes")
    assert (nxt["step_count"][ended] == 0).all()
    assert torch.equal(nxt["step_count"][~ended], stepped["next", "step_count"][~ended])
    assert torch.equal(nxt["canvas"][~ended], stepped["next", "canvas"][~ended])
    assert torch.equal(nxt["observation"][~ended], stepped["next", "observation"][~ended])


@pytest.mark.parametrize("start", ["blank", "image"])
def test_rewards_sum_to_the_fraction_of_loss_removed(bank, start):
    env = make_env(16, references=bank, seed=4, start=start, max_steps=25)
    td = play(env, actions(env, 25))
    l0 = td["initial_loss"][:, 0, 0]
    lt = td["loss"][:, -1, 0]
    total = td["reward"][..., 0].sum(dim=1)
    assert torch.allclose(total, (l0 - lt) / l0, atol=1e-5)
    # Each reward is the change of the loss recomputed from the canvases.
    loss = l2_loss(td["canvas"].flatten(0, 1), td["target"].flatten(0, 1)).view(16, 25)
    assert torch.allclose(loss, td["loss"][..., 0])
    prev = torch.cat([l0[:, None], loss[:, :-1]], dim=1)
    assert torch.allclose(td["reward"][..., 0], (prev - loss) / l0[:, None], atol=1e-6)


def test_step_paints_the_decoded_stroke(bank):
    env = PaintingEnv(3, references=bank, seed=0, alpha=0.7, width_range=(2.0, 6.0), max_move=5.0)
    td = env.reset()
    td["action"] = actions(env, 1)[0]
    out = env.step(td)["next"]
    p0, p1, width, color = env.decoder(td["position"], td["action"])
    assert (p1 - p0).abs().max() <= 5.0 and ((width >= 2.0) & (width <= 6.0)).all()
    expected = render_strokes(td["canvas"], p0, p1, width, color, 0.7)
    assert torch.equal(out["canvas"], expected)
    assert torch.equal(out["position"], p1)


def test_truncation_at_max_steps(bank):
    env = make_env(3, references=bank, seed=0, max_steps=4)
    td = play(env, actions(env, 4))
    assert td["truncated"][..., 0].tolist() == [[False, False, False, True]] * 3
    assert not td["terminated"].any()
    assert torch.equal(td["done"], td["truncated"])
    assert td["step_count"][:, -1, 0].tolist() == [4, 4, 4]


def worsening_env(bank, **kw):
    """An env whose every black stroke makes the canvas worse: target 0.8 gray, canvas white."""
    env = PaintingEnv(2, references=bank, seed=0, max_steps=10, **kw)
    state = TensorDict(
        target=torch.full((2, 3, 41, 41), 0.8),
        canvas=torch.ones(2, 3, 41, 41),
        position=torch.full((2, 2), 20.0),
        batch_size=[2],
    )
    return env, env.reset(state, set_state=True)


def test_critic_condition(bank):
    black = torch.tensor([[0.5, 0.5, 0.5, 0.0, 0.0, 0.0]] * 2)
    env, td = worsening_env(bank, critic_condition=True, t_min=3)
    ends = []
    for _ in range(3):
        td["action"] = black
        td = env.step(td)
        assert (td["next", "reward"] < 0).all()
        ends.append(td["next", "terminated"][:, 0].tolist())
        td = step_mdp(td)
    assert ends == [[False, False], [False, False], [True, True]]  # r_t < 0 for t >= t_min
    env, td = worsening_env(bank, critic_condition=False)
    for _ in range(5):
        td["action"] = black
        td = step_mdp(env.step(td))
        assert not td["done"].any()


def test_start_modes(bank):
    env = PaintingEnv(32, references=bank, seed=0, start="blank")
    assert (env.reset()["canvas"] == 1.0).all()
    env = PaintingEnv(32, references=bank, seed=0, start="image")
    td = env.reset()
    patches = bank.get(torch.arange(len(bank)))
    for canvas, target in zip(td["canvas"], td["target"], strict=True):
        ci = (patches == canvas).flatten(1).all(1).nonzero()[:, 0]
        ti = (patches == target).flatten(1).all(1).nonzero()[:, 0]
        assert len(ci) and len(ti)
        assert set(bank.image_ids[ci].tolist()).isdisjoint(bank.image_ids[ti].tolist())
    assert (td["initial_loss"] > MIN_INITIAL_LOSS).all()


def test_set_state_and_zero_initial_loss(bank):
    env = PaintingEnv(2, references=bank, seed=0)
    flat = torch.full((2, 3, 41, 41), 0.5)
    td = env.reset(TensorDict(target=flat, canvas=flat.clone(), batch_size=[2]), set_state=True)
    assert (td["initial_loss"] == 0).all()
    td["action"] = torch.tensor([[0.5, 0.5, 1.0, 0.0, 0.0, 0.0]] * 2)
    out = env.step(td)["next"]
    assert torch.isfinite(out["reward"]).all() and (out["reward"] < 0).all()
    assert torch.allclose(out["reward"], -out["loss"] / MIN_INITIAL_LOSS)
    with pytest.raises(ValueError, match="target"):
        env.reset(TensorDict(canvas=flat, batch_size=[2]), set_state=True)
    with pytest.raises(ValueError, match="shape"):
        env.reset(TensorDict(target=torch.zeros(2, 3, 20, 20), batch_size=[2]), set_state=True)
    with pytest.raises(ValueError, match="NaN"):
        env.reset(TensorDict(target=torch.full_like(flat, float("nan")), batch_size=[2]), set_state=True)


def test_bad_actions(bank):
    env = PaintingEnv(2, references=bank, seed=0)
    td = env.reset()
    td["action"] = torch.tensor([[0.5, float("nan"), 0.5, 0.5, 0.5, 0.5], [0.5] * 6])
    with pytest.raises(ValueError, match="NaN"):
        env.step(td.clone())
    td["action"] = torch.tensor([[0.5, float("inf"), 0.5, 0.5, 0.5, 0.5], [0.5] * 6])
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step(td.clone())
    # Out-of-range actions are clamped into [0, 1].
    td["action"] = torch.tensor([[1.7, -3.0, 2.0, -0.1, 1.1, 0.5]] * 2)
    wild = env.step(td.clone())["next"]
    td["action"] = td["action"].clamp(0, 1)
    tame = env.step(td.clone())["next"]
    for key in ("canvas", "position", "loss", "reward"):
        assert torch.equal(wild[key], tame[key]), key


def test_bad_arguments(bank):
    for kwargs, match in [
        (dict(start="middle"), "start"),
        (dict(alpha=0.0), "alpha"),
        (dict(max_steps=0), "max_steps"),
        (dict(t_min=-1), "t_min"),
        (dict(width_range=(5.0, 2.0)), "width_range"),
        (dict(max_move=0.0), "max_move"),
        (dict(canvas_size=21), "canvas_size"),
    ]:
        with pytest.raises(ValueError, match=match):
            PaintingEnv(2, references=bank, **kwargs)
    with pytest.raises(ValueError, match="batch_size"):
        PaintingEnv(0, references=bank)
    with pytest.raises(ValueError, match="batch_size"):
        PaintingEnv((2, 3), references=bank)


def test_configurable_canvas_size_and_moves(bank):
    small = PatchBank(bank.patches[:, :, :21, :21].contiguous(), bank.image_ids, bank.names)
    env = make_env(4, canvas_size=21, references=small, max_move=3.0, seed=0, obs_size=21)
    check_env_specs(env)
    td = env.rollout(6)
    assert td["canvas"].shape == (4, 6, 3, 21, 21) and td["observation"].shape == (4, 6, 12, 21, 21)
    steps = td["next", "position"] - td["position"]
    assert steps.abs().max() <= 3.0 + 1e-5
    assert td["next", "position"].min() >= 0 and td["next", "position"].max() <= 20


def test_builtin_references_build_a_cached_bank():
    a = PaintingEnv(2, seed=0)
    b = PaintingEnv(2, seed=0)
    assert a.bank is b.bank  # built once per (size, n, seed)
    assert len(set(a.bank.image_ids.tolist())) == 6  # the built-in photos minus the held-out two


def test_set_state_through_the_transformed_env(bank):
    """``make_env(...).reset(td, set_state=True)`` reaches PaintingEnv with the given state."""
    env = make_env(2, references=bank, seed=0)
    target = torch.rand(2, 3, 41, 41)
    position = torch.tensor([[3.0, 4.0], [40.0, 0.0]])
    td = env.reset(TensorDict(target=target, position=position, batch_size=[2]), set_state=True)
    assert torch.equal(td["target"], target) and torch.equal(td["position"], position)
    assert (td["canvas"] == 1.0).all()


@pytest.mark.slow
def test_compiled_env_matches_eager(bank):
    """make_env(compile=True) (torch.compile'd step_and_maybe_reset) plays the same episodes."""
    kw = dict(references=bank, start="image", critic_condition=True, max_steps=6)
    eager, compiled = make_env(16, seed=5, **kw), make_env(16, seed=5, compile=True, **kw)
    acts = actions(eager, 15)  # past the first episode ends: the reset path runs compiled too
    runs = []
    for env in (eager, compiled):
        td, out = env.reset(), []
        for a in acts:
            td["action"] = a
            step, td = env.step_and_maybe_reset(td)
            out.append(step.clone())
        runs.append(torch.stack(out, dim=1))
    te, tc = runs
    for key in (
        "observation",
        ("next", "observation"),
        ("next", "canvas"),
        ("next", "reward"),
        ("next", "done"),
    ):
        torch.testing.assert_close(tc[key], te[key], atol=1e-5, rtol=1e-5, msg=str(key))
    assert te["next", "done"].any()  # episodes did end (and reset) in the window
    check_env_specs(compiled)
    td = compiled.reset()
    td["action"] = torch.full((16, 6), float("nan"))
    with pytest.raises(ValueError, match="NaN"):
        compiled.step_and_maybe_reset(td)


def test_augment_orders_match_flips_turns_and_channel_swaps():
    x = torch.rand(4, 3, 7, 7, generator=torch.Generator().manual_seed(0))
    maps = dihedral_indices(7)
    assert torch.equal(maps[0], torch.arange(49))
    for g in range(8):
        for order in CHANNEL_ORDERS:
            got = augment_patches(x, maps[g].expand(4, -1), torch.tensor(order).expand(4, -1))
            want = torch.rot90(x.flip(3) if g >= 4 else x, g % 4, (2, 3))[:, list(order)]
            assert torch.equal(got, want), (g, order)


def test_augment_draws_symmetric_variants_of_the_bank_patches(bank):
    bank = PatchBank(bank.patches[::16], bank.image_ids[::16], bank.names)
    patches = bank.patches.float().div(255.0)
    maps, n = dihedral_indices(patches.shape[-1]), len(patches)
    variants = torch.cat(
        [
            augment_patches(patches, maps[g].expand(n, -1), torch.tensor(o).expand(n, -1))
            for g in range(8)
            for o in CHANNEL_ORDERS
        ]
    ).flatten(1)
    plain = patches.flatten(1)

    def nearest(t, pool):
        return torch.cdist(t.flatten(1), pool, compute_mode="donot_use_mm_for_euclid_dist").min(1).values

    td = PaintingEnv(128, references=bank, seed=0, start="image", augment=True).reset()
    for key in ("target", "canvas"):
        assert nearest(td[key], variants).max() < 1e-5  # every patch is one of the 48 variants
        assert (nearest(td[key], plain) > 1e-3).float().mean() > 0.5  # and most are not the patch itself
    td = PaintingEnv(128, references=bank, seed=0, start="image").reset()
    assert nearest(td["target"], plain).max() < 1e-5  # off by default
