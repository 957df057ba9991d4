"""GoalRelabel: hand-worked numbers, the drop rule, the input layouts, env refusal, replay buffers."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, TransformedEnv

from paint_rl.envs.painting_env import PaintingEnv, make_env
from paint_rl.envs.policies import UniformPolicy
from paint_rl.envs.transforms import PaintObservation
from paint_rl.learn.relabel import GoalRelabel, relabel_trajectories
from paint_rl.learn.rollout import collect_trajectories

MASK = ("collector", "mask")


def _img(**pixels: float) -> torch.Tensor:
    """A 3 x 3 grey image (all channels equal), zero except ``p<row><col>=value``."""
    img = torch.zeros(3, 3, 3)
    for name, value in pixels.items():
        img[:, int(name[1]), int(name[2])] = value
    return img


# The hand-built trajectory: 3 x 3 canvases, every channel equal, so L = (sum of squared
# differences over the 9 pixels) / 9.
#   s0 = 0 everywhere
#   s1 = s0 + p22 = 1                (a wrong stroke: the goal has 0 there)
#   s2 = s1 + p01 = 1
#   s3 = goal g: p00 = 0.5, p01 = 1, p11 = 1
# L(s0, g) = (0.25 + 1 + 1) / 9     = 2.25 / 9 = 0.25
# L(s1, g) = (0.25 + 1 + 1 + 1) / 9 = 3.25 / 9
# L(s2, g) = (0.25 + 1 + 1) / 9     = 2.25 / 9   (p01 now right, p22 still wrong)
# L(s3, g) = 0
# r^0 = (2.25 - 3.25) / 9 / 0.25 = -4/9   (the wrong stroke is punished: the corrected sign)
# r^1 = (3.25 - 2.25) / 9 / 0.25 = +4/9
# r^2 = (2.25 - 0) / 9 / 0.25    = 1
# sum = 1; with gamma = 0.5: q^2 = 1, q^1 = 4/9 + 0.5 = 17/18, q^0 = -4/9 + 0.5 * 17/18 = 1/36.
S0, S1, S2 = _img(), _img(p22=1.0), _img(p22=1.0, p01=1.0)
GOAL = _img(p00=0.5, p01=1.0, p11=1.0)
# Brush positions (row, col) of s0..s3: the egocentric 3 x 3 crop at (1, 1) is the whole image.
POSITIONS = torch.tensor([[1.0, 1.0], [0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
REWARDS = [-4 / 9, 4 / 9, 1.0]
RETURNS = [1 / 36, 17 / 18, 1.0]


def _trajectory(canvases: list[torch.Tensor], positions: torch.Tensor) -> TensorDict:
    """A (T,) trajectory in the env's key layout, painted towards an all-ones reference."""
    steps = len(canvases) - 1
    canvas = torch.stack(canvases)
    target = torch.ones_like(canvas[:steps])
    zeros = torch.zeros(steps, 1)
    done = torch.zeros(steps, 1, dtype=torch.bool)
    done[-1] = True
    count = torch.arange(steps + 1)[:, None]
    return TensorDict(
        {
            "canvas": canvas[:-1],
            "target": target,
            "position": positions[:-1],
            "step_count": count[:-1],
            "initial_loss": zeros + 1.0,
            "loss": zeros + 1.0,
            "action": torch.full((steps, 6), 0.5),
            "next": {
                "canvas": canvas[1:],
                "target": target.clone(),
                "position": positions[1:],
                "step_count": count[1:],
                "initial_loss": zeros + 1.0,
                "loss": zeros + 1.0,
                "reward": zeros + 7.0,  # whatever the env said about the old target
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros_like(done),
            },
        },
        batch_size=[steps],
    )


def _hand() -> TensorDict:
    return _trajectory([S0, S1, S2, GOAL], POSITIONS)


def _blank(steps: int = 2, value: float = 0.0) -> TensorDict:
    """A degenerate trajectory: the strokes change (almost) nothing, so L(s0, sT) ~ 0."""
    canvases = [_img()] + [_img(p00=value) for _ in range(steps)]
    return _trajectory(canvases, POSITIONS[: steps + 1])


def _padded(*trajectories: TensorDict, width: int = 4) -> TensorDict:
    """Rows padded with zeros to ``width`` steps, with the collector's mask."""
    rows = []
    for traj in trajectories:
        pad = traj[:1].apply(torch.zeros_like).expand(width - traj.shape[0]).clone()
        row = torch.cat([traj, pad])
        row.set(MASK, torch.arange(width) < traj.shape[0])
        rows.append(row)
    return torch.stack(rows)


def _relabel(**kwargs) -> GoalRelabel:
    return GoalRelabel(gamma=0.5, size=3, **kwargs)


def _check_hand(out: TensorDict, row: int = 0) -> None:
    r = out[row]
    valid = r.get(MASK)
    assert valid.tolist()[:3] == [True, True, True] and not valid[3:].any()
    torch.testing.assert_close(r["next", "reward"][:3, 0], torch.tensor(REWARDS))
    torch.testing.assert_close(r["value_target"][:3, 0], torch.tensor(RETURNS))
    # the goal replaces the reference, and the losses are measured against it
    for key in ("target", ("next", "target")):
        torch.testing.assert_close(r[key][:3], GOAL.expand(3, 3, 3, 3))
    torch.testing.assert_close(r["initial_loss"][:3, 0], torch.full((3,), 0.25))
    torch.testing.assert_close(r["loss"][:3, 0], torch.tensor([2.25, 3.25, 2.25]) / 9)
    torch.testing.assert_close(r["next", "loss"][:3, 0], torch.tensor([3.25, 2.25, 0.0]) / 9)
    assert r["next", "done"][:3, 0].tolist() == [False, False, True]
    # o^0 = Obs(s0, g) at (1, 1): crops are the whole images, global views are the images.
    torch.testing.assert_close(r["observation"][0], torch.cat([S0, GOAL, S0, GOAL]))
    # o^1 = Obs(s1, g) at (0, 0): crop[i, j] = image[i - 1, j - 1], zero outside. s1's only
    # painted pixel (2, 2) falls outside; the goal's (0,0)=.5, (0,1)=1, (1,1)=1 land at
    # (1,1), (1,2), (2,2).
    crop_goal = _img(p11=0.5, p12=1.0, p22=1.0)
    torch.testing.assert_close(r["observation"][1], torch.cat([torch.zeros(3, 3, 3), crop_goal, S1, GOAL]))
    # next observation of the last step: Obs(s3 = g, g) at (2, 2): crop[i, j] = image[i + 1, j + 1],
    # so only g's (1, 1) = 1 shows, at (0, 0); canvas and goal views agree.
    crop_end = _img(p00=1.0)
    torch.testing.assert_close(r["next", "observation"][2], torch.cat([crop_end, crop_end, GOAL, GOAL]))


def test_hand_built_trajectory_padded():
    out = _relabel()(_padded(_hand()))
    assert out.shape == (1, 3)  # padded to the longest trajectory of the batch
    _check_hand(out)
    # the action is carried through untouched
    torch.testing.assert_close(out["action"][0, :3], torch.full((3, 6), 0.5))


def test_hand_built_trajectory_in_every_layout():
    relabel = _relabel()
    # one trajectory, (T,)
    _check_hand(relabel(_hand()))
    # episodes back to back, delimited by done: (T,) "cat" layout and (B, T) rollout rows
    cat = torch.cat([_blank(2, 0.5), _hand()])
    out = relabel(cat)
    assert out.shape == (2, 3)
    _check_hand(out[1:])
    rows = torch.stack([torch.cat([_hand(), _blank(3, 0.5)]), torch.cat([_blank(3, 0.5), _hand()])])
    out = relabel(rows)
    assert out.shape == (4, 3)  # two episodes per row, in order
    _check_hand(out[0:1])
    _check_hand(out[3:4])


def test_degenerate_trajectories_dropped():
    relabel = _relabel()
    # L(s0, sT) = 0 (nothing painted) and 1e-6 (under min_initial_loss = 1e-4) are dropped;
    # 0.5 on one pixel gives L = 0.25 / 9 and is kept.
    batch = _padded(_blank(2, 0.0), _hand(), _blank(3, 0.003), _blank(2, 0.5))
    out = relabel(batch)
    assert out.shape == (2, 3)
    _check_hand(out, row=0)
    torch.testing.assert_close(out[1]["next", "reward"][:2, 0], torch.tensor([1.0, 0.0]))
    # the padded slot of the 2-step trajectory is zeros and masked out
    assert not out[1][MASK][2] and (out[1]["observation"][2] == 0).all() and out[1]["value_target"][2] == 0
    # everything dropped: an empty batch of the right keys, and no samples
    empty = relabel(_padded(_blank(2, 0.0)))
    assert empty.shape[0] == 0 and empty["observation"].shape[-3:] == (12, 3, 3)
    assert relabel_trajectories(_padded(_blank(2, 0.0)), relabel).shape == (0,)
    # a higher threshold drops the 0.25 / 9 trajectory too
    assert _relabel(min_initial_loss=0.05)(batch).shape[0] == 1


def test_flat_output_and_idempotence():
    batch = _padded(_blank(2, 0.0), _hand(), _blank(3, 0.5))
    padded = _relabel()(batch)
    flat = _relabel(out_format="flat")(batch)
    assert flat.batch_dims == 1 and flat.shape[0] == int(padded[MASK].sum()) == 6
    for key in ("observation", ("next", "observation"), ("next", "reward"), "value_target", ("next", "done")):
        torch.testing.assert_close(flat[key], padded[key][padded[MASK]])
    # relabelling relabelled trajectories changes nothing: the goal is already the final canvas
    again = _relabel(out_format="flat")(flat)
    for key in ("target", "observation", ("next", "reward"), "value_target", "loss"):
        torch.testing.assert_close(again[key], flat[key])
    with pytest.raises(ValueError, match="out_format"):
        GoalRelabel(out_format="ragged")


def test_relabel_trajectories_flat_samples():
    flat = relabel_trajectories(_padded(_hand(), _blank(2, 0.0)), _relabel())
    assert flat.shape == (3,)
    torch.testing.assert_close(flat["value_target"][:, 0], torch.tensor(RETURNS))
    torch.testing.assert_close(flat["next", "reward"][:, 0], torch.tensor(REWARDS))
    assert flat["observation"].shape == (3, 12, 3, 3) and flat["action"].shape == (3, 6)
    state = relabel_trajectories(_padded(_hand()), _relabel(), with_observation=False)
    assert "observation" not in state
    # a PaintObservation on the state gives back the relabelled observation
    rebuilt = PaintObservation(size=3)(state.clone())
    torch.testing.assert_close(rebuilt["observation"], flat["observation"])


def test_bad_input_errors():
    relabel = _relabel()
    with pytest.raises(ValueError, match="no 'position'"):
        relabel(_hand().exclude("position"))
    with pytest.raises(ValueError, match="gamma"):
        GoalRelabel(gamma=1.5)
    with pytest.raises(ValueError, match="no valid step"):
        batch = _padded(_hand())
        batch.set(MASK, torch.zeros(1, 4, dtype=torch.bool))
        relabel(batch)


def test_raises_on_env(bank):
    """On an env it refuses at the first reset or step, and to relabel while it has an env parent."""
    for env in (
        TransformedEnv(PaintingEnv(2, references=bank, seed=0), GoalRelabel()),
        TransformedEnv(PaintingEnv(2, references=bank, seed=0), Compose(PaintObservation(), GoalRelabel())),
    ):
        with pytest.raises(ValueError, match="not on an env"):
            env.reset()
    env = make_env(2, references=bank, seed=0, max_steps=3)
    data = env.rollout(3)
    relabel = GoalRelabel.from_env(env)
    env.append_transform(relabel)
    with pytest.raises(ValueError, match="not on an env"):
        env.rollout(3)
    with pytest.raises(ValueError, match="not on an env"):
        relabel(data)


def test_as_collector_postproc(bank):
    """``Collector(..., postproc=GoalRelabel(...))`` yields relabelled whole trajectories."""
    from torchrl.collectors import Collector

    env = make_env(2, references=bank, seed=0, max_steps=4)
    relabel = GoalRelabel.from_env(env, out_format="flat")
    collector = Collector(
        env,
        None,
        frames_per_batch=8,
        total_frames=16,
        postproc=relabel,
        auto_register_policy_transforms=False,
    )
    for batch in collector:
        ends = batch["next", "done"][:, 0]
        assert ends[-1]
        # every kept trajectory's rewards sum to 1 (its final canvas is its goal)
        starts = torch.cat([torch.tensor([True]), ends[:-1]])
        traj = torch.cumsum(starts.long(), 0) - 1
        sums = torch.zeros(int(traj.max()) + 1).index_add_(0, traj, batch["next", "reward"][:, 0])
        torch.testing.assert_close(sums, torch.ones_like(sums), atol=1e-4, rtol=0)
        torch.testing.assert_close(batch["target"], batch["next", "canvas"][ends][traj])
    collector.shutdown()


def test_on_replay_buffer():
    data = _padded(_hand(), _blank(2, 0.0), _hand())
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(8), transform=_relabel(), batch_size=3)
    rb.extend(data)
    # reading the buffer runs the transform: the degenerate row is dropped at sampling time
    whole = rb[:]
    assert whole.shape == (2, 3)
    _check_hand(whole, 0)
    _check_hand(whole, 1)
    sample = rb.sample()
    assert sample.shape[0] <= 3 and sample.shape[1] == 3
    sums = (sample["next", "reward"][..., 0] * sample[MASK]).sum(1)
    torch.testing.assert_close(sums, torch.ones_like(sums))
    # the stored data stays as collected
    torch.testing.assert_close(rb.storage[:]["next", "reward"], data["next", "reward"])


def _check_real(out: TensorDict, gamma: float) -> None:
    mask = out.get(MASK)
    reward = out["next", "reward"][..., 0]
    q = out["value_target"][..., 0]
    # every kept trajectory removes all of its initial loss w.r.t. its own final canvas
    torch.testing.assert_close((reward * mask).sum(1), torch.ones(out.shape[0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(q[:, :-1], reward[:, :-1] + gamma * q[:, 1:] * mask[:, 1:], atol=1e-5, rtol=0)
    last = mask.sum(1) - 1
    end = out["next", "observation"][torch.arange(out.shape[0]), last]
    # at the end the canvas is the goal: canvas and goal views agree
    torch.testing.assert_close(end[:, 0:3], end[:, 3:6])
    torch.testing.assert_close(end[:, 6:9], end[:, 9:12])
    assert (out["next", "done"][..., 0] == (torch.arange(out.shape[1]) == last[:, None])).all()


def test_real_env_rollouts(bank):
    env = make_env(3, references=bank, seed=0, max_steps=6, critic_condition=True, t_min=2)
    relabel = GoalRelabel.from_env(env, gamma=0.9)
    # collector trajectories, padded
    padded = collect_trajectories(env, None, 5, torch.Generator().manual_seed(0))
    out = relabel(padded)
    assert out.shape[0] == 5  # several random strokes: each of these trajectories changes the canvas visibly
    _check_real(out, 0.9)
    # the observation is the env's own transform applied with the goal as target
    goal = out["next", "canvas"][torch.arange(5), out[MASK].sum(1) - 1]
    again = PaintObservation()(
        TensorDict(canvas=out["canvas"][:, 0], target=goal, position=out["position"][:, 0], batch_size=[5])
    )
    torch.testing.assert_close(again["observation"], out["observation"][:, 0])
    # a plain rollout: (B, T), several episodes per row, the last ones cut by the rollout's end
    rollout = env.rollout(10, UniformPolicy(6, torch.Generator().manual_seed(1)), break_when_any_done=False)
    out = relabel(rollout)
    episodes = int(rollout["next", "done"].sum()) + int((~rollout["next", "done"][:, -1]).sum())
    assert out.shape[0] == episodes
    _check_real(out, 0.9)
    complete = GoalRelabel.from_env(env, gamma=0.9, complete_only=True)(rollout)
    assert complete.shape[0] == int(rollout["next", "done"].sum())
    assert (complete["step_count"][:, 0] == 0).all()


def test_from_env_tiled(bank):
    env = make_env(1, references=bank, seed=0, max_steps=2, layout="tiled")
    out = GoalRelabel.from_env(env)(env.rollout(2))
    assert out["observation"].shape == (1, 2, 3, 82, 82)
    with pytest.raises(ValueError, match="no PaintObservation"):
        GoalRelabel.from_env(PaintingEnv(1, references=bank))
