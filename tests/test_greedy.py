import pytest
import torch

from paint_rl.envs.greedy import GreedyPolicy, _candidate_deltas, greedy_actions, write_expert_dataset
from paint_rl.envs.observation import build_observation
from paint_rl.envs.painting_env import make_env
from paint_rl.envs.sim import ActionDecoder, l2_loss
from paint_rl.render.brushes import RoundBrush, get_brush
from paint_rl.render.raster import render_strokes


def _patches(bank, n=8):
    target = bank.get(torch.arange(n))
    return torch.ones_like(target), target


def test_closed_form_deltas_equal_compositing(bank):
    canvas, target = _patches(bank, 3)
    canvas = bank.get(torch.arange(3, 6))  # a non-blank start makes every term count
    k, s = 10, 41
    g = torch.Generator().manual_seed(1)
    dec = ActionDecoder(s, 20, (1.0, 12.0))
    cand = torch.rand((3, k, 6), generator=g)
    pos = torch.rand((3, 2), generator=g) * 40
    p0, p1, width, _ = dec(pos.repeat_interleave(k, 0), cand.reshape(-1, 6))
    rows = torch.arange(s, dtype=torch.float32).view(1, s, 1)
    cover = get_brush().coverage(p0, p1, width, rows, rows.view(1, 1, s)).view(3, k, s, s)
    optimal = torch.arange(k) < 5
    delta, colors = _candidate_deltas(canvas, target, cover, cand[..., 3:], optimal, 0.7)
    x = canvas.repeat_interleave(k, 0)
    t = target.repeat_interleave(k, 0)
    new = render_strokes(x, p0, p1, width, colors.reshape(-1, 3), 0.7)
    brute = ((new - t).square().flatten(1).sum(1) - (x - t).square().flatten(1).sum(1)).view(3, k)
    torch.testing.assert_close(delta, brute, atol=2e-3, rtol=1e-3)
    # random-colour candidates keep their colour; optimal ones beat their random colour
    assert torch.equal(colors[:, 5:], cand[:, 5:, 3:])
    rand_delta, _ = _candidate_deltas(
        canvas, target, cover, cand[..., 3:], torch.zeros(k, dtype=torch.bool), 0.7
    )
    assert torch.all(delta[:, :5] <= rand_delta[:, :5] + 1e-3)


def test_greedy_lowers_the_loss_and_reports_exact_gains(bank):
    canvas, target = _patches(bank)
    dec = ActionDecoder(41, 20, (1.0, 12.0))
    position = torch.full((8, 2), 20.0)
    g = torch.Generator().manual_seed(0)
    actions, gains = greedy_actions(canvas, target, position, dec, k=32, generator=g)
    assert actions.shape == (8, 6) and gains.shape == (8,)
    assert torch.all((actions >= 0) & (actions <= 1))
    p0, p1, w, c = dec(position, actions)
    painted = render_strokes(canvas, p0, p1, w, c)
    torch.testing.assert_close(gains, (l2_loss(canvas, target) - l2_loss(painted, target))[:, 0])
    assert torch.all(gains > 0)


def test_more_candidates_find_better_strokes(bank):
    canvas, target = _patches(bank)
    dec = ActionDecoder(41, 20, (1.0, 12.0))
    position = torch.full((8, 2), 20.0)
    few = greedy_actions(canvas, target, position, dec, k=2, generator=torch.Generator().manual_seed(0))[1]
    many = greedy_actions(canvas, target, position, dec, k=128, generator=torch.Generator().manual_seed(0))[1]
    assert many.mean() > few.mean()


def test_greedy_works_for_a_brush_with_its_own_compositing(bank):
    class Multiply(RoundBrush):
        name = "multiply-test"

        def composite(self, canvas, coverage, color, alpha):
            return canvas * (1 - coverage[:, None] * (1 - color[:, :, None, None]))

    canvas, target = _patches(bank, 4)
    dec = ActionDecoder(41, 20, (1.0, 12.0))
    pos = torch.full((4, 2), 20.0)
    _, gains = greedy_actions(
        canvas, target, pos, dec, k=16, generator=torch.Generator().manual_seed(0), brush=Multiply()
    )
    assert torch.all(gains > 0)


def test_bad_arguments(bank):
    canvas, target = _patches(bank, 1)
    dec = ActionDecoder(41, 20, (1.0, 12.0))
    with pytest.raises(ValueError, match="k must be"):
        greedy_actions(canvas, target, torch.zeros(1, 2), dec, k=0)
    with pytest.raises(ValueError, match="color_fraction"):
        greedy_actions(canvas, target, torch.zeros(1, 2), dec, color_fraction=2.0)


def test_greedy_policy_on_the_env(bank):
    env = make_env(8, references=bank, seed=0)
    policy = GreedyPolicy.from_env(env, k=32, seed=0)
    td = env.rollout(10, policy)
    score = td["next", "reward"].sum(1).mean().item()
    assert score > 0.5  # ten greedy strokes remove most of the error of a 41 x 41 patch
    # same seeds, same strokes
    runs = [make_env(8, references=bank, seed=1) for _ in range(2)]
    a, b = (e.rollout(3, GreedyPolicy.from_env(e, k=8, seed=5))["action"] for e in runs)
    assert torch.equal(a, b)


def test_expert_dataset_round_trip(bank, tmp_path):
    env = make_env(4, references=bank, seed=0, max_steps=6)
    path = tmp_path / "expert.pt"
    data = write_expert_dataset(env, 6, path, k=16, seed=3)
    loaded = torch.load(path, weights_only=True)
    assert set(loaded) >= {"observation", "action"}
    n = loaded["action"].shape[0]
    assert loaded["observation"].shape == (n, 12, 41, 41)
    assert loaded["action"].shape == (n, 6)
    assert 6 <= n <= 6 * 6
    assert torch.equal(loaded["action"], data["action"])
    assert set(loaded["episode"].tolist()) == set(range(6))
    assert torch.all(loaded["reward"] > 0)  # only improving strokes are expert moves
    assert not list(tmp_path.glob(".*tmp*"))
    # the first observation of each episode is the env's reset observation for the same seed
    env.set_seed(3)
    reset = env.reset()
    first = (loaded["step"] == 0) & (loaded["episode"] < 4)
    expected = build_observation(reset["canvas"], reset["target"], reset["position"])
    torch.testing.assert_close(loaded["observation"][first], expected[loaded["episode"][first]])


def test_greedy_policy_with_the_default_decoder(bank):
    env = make_env(4, references=bank, seed=0)
    td = env.rollout(3, GreedyPolicy(k=8, seed=0))
    assert td["action"].shape == (4, 3, 6)
    assert td["next", "reward"].sum(1).min() > 0
