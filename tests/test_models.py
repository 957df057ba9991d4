"""The paper's networks and TorchRL's ClipPPOLoss over them."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives.value import GAE

from paint_rl.envs.painting_env import make_env
from paint_rl.learn.models import CNNTrunk, grow_state, grown_part, keep_channels_last, make_models
from paint_rl.train.ppo import make_loss


class Algo:  # the ClipPPOLoss fields of cfg.algo
    clip_epsilon = 0.2
    entropy_coeff = 1e-3
    critic_coeff = 0.5
    loss_critic_type = "smooth_l1"
    normalize_advantage = True


@pytest.mark.parametrize(("layout", "shape"), [("stacked", (12, 41, 41)), ("tiled", (3, 82, 82))])
def test_models_follow_the_env_spec(layout, shape, bank):
    env = make_env(3, layout=layout, references=bank, seed=0)
    obs_shape = env.observation_spec["observation"].shape[1:]
    assert tuple(obs_shape) == shape
    actor, critic = make_models(obs_shape)
    td = env.reset()
    actor(td)
    critic(td)
    assert td["action"].shape == (3, 6)
    assert td["state_value"].shape == (3, 1)
    assert env.action_spec.is_in(td["action"])
    rollout = env.rollout(4, actor)
    assert rollout["action"].shape == (3, 4, 6)


def test_trunk_matches_the_paper_and_rejects_small_inputs():
    trunk = CNNTrunk((12, 41, 41))
    convs = [m for m in trunk.convs if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size[0], c.stride[0]) for c in convs] == [
        (64, 8, 4),
        (64, 4, 2),
        (64, 3, 1),
    ]
    assert trunk.fc[0].out_features == 512
    with pytest.raises(ValueError, match="too small"):
        CNNTrunk((12, 20, 20))
    with pytest.raises(ValueError, match=r"\(C, H, W\)"):
        CNNTrunk((12, 41))


def test_trunk_runs_channels_last_on_contiguous_weights_and_computes_what_nchw_does():
    torch.manual_seed(0)
    trunk = CNNTrunk((12, 41, 41), fine=4)
    assert trunk.memory_format is torch.channels_last
    # the parameters stay plain contiguous tensors (Gloo's weight sync, orthogonal init, view)
    assert all(p.is_contiguous() for p in trunk.parameters())
    torch.nn.init.orthogonal_(trunk.convs[0].weight)
    nchw = CNNTrunk((12, 41, 41), fine=4).use_memory_format(torch.contiguous_format)
    nchw.load_state_dict(trunk.state_dict())
    with torch.no_grad():  # the fine branch starts at zero: give it weights so that it counts
        for t in (trunk, nchw):
            t.fine[-1].weight.copy_(
                torch.linspace(-0.01, 0.01, t.fine[-1].weight.numel()).view_as(t.fine[-1].weight)
            )
    x = torch.rand(5, 12, 41, 41)
    first = trunk._run(trunk.convs[:2], x)
    assert first.is_contiguous(memory_format=torch.channels_last) and not first.is_contiguous()
    out, ref = trunk(x), nchw(x)
    torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-5)
    out.square().sum().backward()
    ref.square().sum().backward()
    for (name, a), b in zip(trunk.named_parameters(), nchw.parameters(), strict=True):
        assert a.grad.is_contiguous(), name
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-3, atol=1e-4)
    with pytest.raises(ValueError, match="memory_format"):
        trunk.use_memory_format(torch.preserve_format)


def test_kept_channels_last_weights_compute_the_same_without_the_copies():
    torch.manual_seed(0)
    actor, critic = make_models((12, 41, 41), fine=4)
    x = torch.rand(3, 12, 41, 41)
    td = TensorDict({"observation": x}, batch_size=[3])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        before = actor(td.clone())["action"], critic(td.clone())["state_value"]
        assert keep_channels_last(actor) is actor and keep_channels_last(critic) is critic
        after = actor(td.clone())["action"], critic(td.clone())["state_value"]
    for a, b in zip(before, after, strict=True):
        assert torch.equal(a, b)  # the copy was these very numbers in this very layout
    convs = [m for m in actor.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == 4  # three in the trunk, one in the fine branch
    for conv in convs:
        w = conv.weight
        assert w.is_contiguous(memory_format=torch.channels_last)
        assert w.shape[-1] == 1 or not w.is_contiguous()  # a 1 x 1 kernel is both layouts at once
        # the trunk's per-call copy, permute(...).contiguous(), is now the weight's own storage
        assert w.permute(0, 2, 3, 1).contiguous().data_ptr() == w.data_ptr()
    # a trunk that runs NCHW keeps its weights as they are
    nchw = CNNTrunk((12, 41, 41)).use_memory_format(torch.contiguous_format)
    keep_channels_last(nchw)
    assert all(p.is_contiguous() for p in nchw.parameters())


def test_the_loaded_policy_keeps_its_weights_channels_last():
    from paint_rl.painter.agents import PolicyAgent

    agent = PolicyAgent.from_checkpoint()  # the bundled policy, loaded to be run only
    convs = [m for m in agent.actor.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs and all(c.weight.is_contiguous(memory_format=torch.channels_last) for c in convs)


def test_a_grown_fine_branch_keeps_the_policy_then_learns():
    paper, _ = make_models((12, 41, 41))
    grown, _ = make_models((12, 41, 41), fine=8)
    kept = grow_state(grown, paper.state_dict())
    assert kept and all(".fine." in k for k in kept)
    td = TensorDict(observation=torch.rand(5, 12, 41, 41), batch_size=[5])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(grown(td.clone())["loc"], paper(td.clone())["loc"])
        grown(td)["loc"].square().sum().backward()
    trunk = grown.module[0].module[0]  # ProbabilisticActor -> TensorDictModule -> Sequential[trunk, ...]
    assert isinstance(trunk, CNNTrunk) and trunk.fine[-1].weight.shape == (512, 8 * 9 * 9)
    assert trunk.fine[-1].weight.grad.abs().sum() > 0  # the zero layer moves at the first step
    assert trunk.fc[0].weight.grad.abs().sum() > 0
    with pytest.raises(RuntimeError):  # only fine weights may be missing
        grow_state(grown, {k: v for k, v in paper.state_dict().items() if "fc" not in k})
    with pytest.raises(ValueError, match=">= 0"):
        CNNTrunk((12, 41, 41), fine=-1)


def test_grown_parts_are_told_apart_by_their_keys():
    assert grown_part("module.0.module.0.fine.3.weight") == "the fine branch"
    assert grown_part("fine.0.bias") == "the fine branch"  # a key of the trunk itself
    assert grown_part("module.0.module.pick.head.weight") == "the selection head"
    assert grown_part("module.0.module.0.convs.0.weight") is None
    assert grown_part("module.0.module.0.refine.weight") is None  # only whole names count


def test_deterministic_action_is_repeatable_and_random_is_not():
    actor, _ = make_models((12, 41, 41))
    td = TensorDict(observation=torch.rand(5, 12, 41, 41), batch_size=[5])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = actor(td.clone())["action"]
        b = actor(td.clone())["action"]
    torch.testing.assert_close(a, b)
    with set_exploration_type(ExplorationType.RANDOM):
        c = actor(td.clone())["action"]
    assert not torch.allclose(a, c)


def test_log_prob_of_clamped_boundary_actions_is_finite():
    """Behaviour cloning clamps expert actions into (eps, 1 - eps); the log-likelihood must stay finite."""
    actor, _ = make_models((12, 41, 41))
    td = actor.get_dist_params(TensorDict(observation=torch.rand(4, 12, 41, 41), batch_size=[4]))
    dist = actor.build_dist_from_params(td)
    eps = 1e-4
    actions = torch.tensor([[0.0, 1.0, 0.5, 0.0, 1.0, 0.2]] * 4).clamp(eps, 1 - eps)
    assert torch.isfinite(dist.log_prob(actions)).all()


def test_shared_trunk_is_one_module():
    actor, critic = make_models((12, 41, 41), shared_trunk=True)
    actor_params = {id(p) for p in actor.parameters()}
    shared = [p for p in critic.parameters() if id(p) in actor_params]
    assert len(shared) == 8  # 3 convs + the FC layer, weight and bias each


def test_clip_ppo_loss_keys_and_gradients(bank):
    env = make_env(4, references=bank, seed=0)
    actor, critic = make_models(env.observation_spec["observation"].shape[1:])
    loss = make_loss(actor, critic, Algo)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():  # as a collector does
        data = env.rollout(6, actor)
        GAE(gamma=0.99, lmbda=0.95, value_network=critic)(data)
    out = loss(data.reshape(-1))
    for key in ("loss_objective", "loss_critic", "loss_entropy", "entropy", "clip_fraction", "kl_approx"):
        assert key in out, key
    total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
    assert total.shape == ()
    total.backward()
    for name, module in (("actor", actor), ("critic", critic)):
        grads = [p.grad for p in module.parameters()]
        assert all(g is not None and torch.isfinite(g).all() for g in grads), name
        assert sum(float(g.abs().sum()) for g in grads) > 0, name
