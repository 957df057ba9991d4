"""Learned search at run time: ``PolicyAgent(proposals=K)`` and ``--proposals`` on the commands."""

from __future__ import annotations

import argparse
import json

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from paint_rl.cli import evaluate as evaluate_cmd
from paint_rl.envs.observation import build_observation
from paint_rl.envs.sim import ActionDecoder
from paint_rl.learn.search_bc import SearchPolicy, proposal_policy, retry_losing, score_actions
from paint_rl.painter.agents import DEFAULT_SAMPLING, PolicyAgent, make_agent
from tests.ssl_models import tiny_actor, tiny_critic


def _windows(b: int = 16, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        canvas=torch.rand(b, 3, 41, 41, generator=g),
        target=torch.rand(b, 3, 41, 41, generator=g),
        position=torch.rand(b, 2, generator=g) * 40,
        step_count=torch.zeros(b, 1, dtype=torch.int64),
        batch_size=[b],
    )


def _gain(windows, action, decoder):
    return score_actions(
        windows["canvas"], windows["target"], windows["position"], action[:, None], decoder, colors="own"
    )[0][:, 0]


def test_one_proposal_is_the_deterministic_policy():
    actor, critic = tiny_actor(), tiny_critic()
    windows, decoder = _windows(), ActionDecoder(41, 20, (1.0, 12.0))
    action, keep = PolicyAgent(actor, critic, proposals=1).act(windows, decoder)
    obs = build_observation(windows["canvas"], windows["target"], windows["position"])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        mode = actor(TensorDict(observation=obs, batch_size=[16]))["action"]
    torch.testing.assert_close(action, mode)
    assert keep.shape == (16,)


def test_more_proposals_paint_better_strokes():
    actor = tiny_actor()
    windows, decoder = _windows(32, seed=1), ActionDecoder(41, 20, (1.0, 12.0))
    one, _ = PolicyAgent(actor, proposals=1).act(windows, decoder)
    eight, _ = PolicyAgent(actor, proposals=8, seed=0).act(windows, decoder)  # own colours
    g1, g8 = _gain(windows, one, decoder), _gain(windows, eight, decoder)
    assert torch.all(g8 >= g1 - 1e-7)  # the mean is among the proposals
    assert (g8 > g1).float().mean() > 0.5  # and better on most windows
    again, _ = PolicyAgent(actor, proposals=8, seed=0).act(windows, decoder)
    assert torch.equal(eight, again)  # seeded
    # least-squares colours: never worse than the deterministic policy recoloured the same way
    one_opt, _ = PolicyAgent(actor, proposals=1, color="optimal").act(windows, decoder)
    eight_opt, _ = PolicyAgent(actor, proposals=8, color="optimal").act(windows, decoder)
    assert torch.all(_gain(windows, eight_opt, decoder) >= _gain(windows, one_opt, decoder) - 1e-6)
    assert torch.all(_gain(windows, eight_opt, decoder) >= g8 - 1e-6)


def test_proposals_must_be_positive():
    with pytest.raises(ValueError, match="proposals"):
        PolicyAgent(tiny_actor(), proposals=0)


def test_make_agent_passes_proposals_to_the_bundled_policy():
    agent = make_agent("policy", proposals=4, seed=1)
    assert isinstance(agent, PolicyAgent) and agent.proposals == 4
    action, keep = agent.act(_windows(4), ActionDecoder(41, 20, (1.0, 12.0)))
    assert action.shape == (4, 6) and keep.shape == (4,)


def test_evaluate_scores_each_k(tmp_path):
    parser = argparse.ArgumentParser()
    evaluate_cmd.add_arguments(parser)
    out = tmp_path / "eval.json"
    args = parser.parse_args(["paint_rl/assets/policy.pt", "--out", str(out), "--n", "8", "--max-steps", "1"])
    args.proposals = "1,4"
    assert evaluate_cmd.run(args) == 0
    report = json.loads(out.read_text())
    assert set(report["proposals"]) == {"1", "4"}
    assert report["policy"] == report["proposals"]["1"]
    for b in ("benchmark1", "benchmark2"):
        # one stroke from the same start states: K = 4 (the mean among its proposals) is never worse
        assert report["proposals"]["4"][f"{b}/score"] > report["proposals"]["1"][f"{b}/score"]
    with pytest.raises(ValueError, match="proposals"):
        evaluate_cmd.parse_proposals("0")


def test_the_temperature_and_the_sampling_reach_the_proposals(monkeypatch):
    import paint_rl.learn.search_bc as search_bc

    seen = []
    original = search_bc.policy_proposals

    def spy(loc, scale, k, generator=None, *, temperature=1.0, sampling="iid"):
        seen.append((temperature, sampling))
        return original(loc, scale, k, generator, temperature=temperature, sampling=sampling)

    monkeypatch.setattr(search_bc, "policy_proposals", spy)
    windows, decoder = _windows(8), ActionDecoder(41, 20, (1.0, 12.0))
    a1, _ = PolicyAgent(tiny_actor(), proposals=8, temperature=1.0, sampling="iid", seed=0).act(
        windows, decoder
    )
    a3, _ = PolicyAgent(tiny_actor(), proposals=8, temperature=3.0, sampling="iid", seed=0).act(
        windows, decoder
    )
    a_o, _ = PolicyAgent(tiny_actor(), proposals=8, seed=0).act(windows, decoder)  # the default sampling
    assert seen == [(1.0, "iid"), (3.0, "iid"), (1.0, DEFAULT_SAMPLING)] and DEFAULT_SAMPLING == "orthogonal"
    assert not torch.equal(a1, a3) and not torch.equal(a1, a_o)
    with pytest.raises(ValueError, match="temperature"):
        PolicyAgent(tiny_actor(), proposals=8, temperature=0.0)
    with pytest.raises(ValueError, match="sampling"):
        PolicyAgent(tiny_actor(), proposals=8, sampling="sobol")
    assert make_agent("policy", proposals=4, temperature=2.5).temperature == 2.5
    assert make_agent("policy", proposals=4, sampling="orthogonal").sampling == "orthogonal"
    from paint_rl.cli import main

    for bad in (["--temperature", "-1"], ["--sampling", "sobol"]):
        with pytest.raises(SystemExit) as exc:
            main(["evaluate", "ckpt.pt", "--out", "e.json", *bad])
        assert exc.value.code == 2


def _nearly_painted(b: int = 32, seed: int = 2) -> TensorDict:
    """Windows whose canvas already equals the (noisy) target but for an 8 x 8 patch a few pixels
    from the brush: most strokes paint over right pixels and raise the loss, a few reach the patch."""
    windows = _windows(b, seed)
    target = windows["target"]
    canvas = target.clone()
    canvas[:, :, 26:34, 26:34] = 1.0 - target[:, :, 26:34, 26:34]
    windows["canvas"] = canvas
    windows["position"] = torch.full((b, 2), 18.0)
    return windows


def test_retry_losing_searches_again_only_where_the_best_loses():
    best = torch.zeros(4, 6)
    gain = torch.tensor([0.5, -0.2, 0.0, -0.1])
    asked = []

    def draw(rows):
        asked.append(rows.tolist())
        gains = torch.tensor([[-0.3, 0.1], [-0.5, -0.4], [-0.2, -0.05]])[: rows.numel()]
        return gains, torch.ones(rows.numel(), 2, 6) * (1 + torch.arange(2.0)).view(1, 2, 1)

    out, out_gain, extra = retry_losing(best, gain, draw, retries=2)
    # first retry, rows 1, 2 and 3: row 1 finds 0.1 (its second candidate), row 2 keeps its 0.0
    # over -0.4, row 3 takes -0.05 over its -0.1
    assert asked[0] == [1, 2, 3]
    # second retry, the rows still at <= 0: row 2 now draws [-0.3, 0.1], row 3 [-0.5, -0.4]
    assert asked[1] == [2, 3] and extra == 6 + 4
    torch.testing.assert_close(out_gain, torch.tensor([0.5, 0.1, 0.1, -0.05]))
    assert torch.equal(out[0], torch.zeros(6)) and torch.equal(out[1], torch.full((6,), 2.0))
    assert torch.equal(out[2], torch.full((6,), 2.0)) and torch.equal(out[3], torch.full((6,), 2.0))
    assert torch.equal(gain, torch.tensor([0.5, -0.2, 0.0, -0.1]))  # inputs untouched
    unchanged = retry_losing(best, gain, draw, retries=0)
    assert torch.equal(unchanged[1], gain) and unchanged[2] == 0
    with pytest.raises(ValueError, match="retries"):
        retry_losing(best, gain, draw, retries=-1)


def test_retries_find_gaining_strokes_where_every_proposal_loses():
    actor, decoder = tiny_actor(), ActionDecoder(41, 20, (1.0, 12.0))
    windows = _nearly_painted()
    first, _ = PolicyAgent(actor, proposals=4, color="optimal", seed=0).act(windows, decoder)
    again, _ = PolicyAgent(actor, proposals=4, color="optimal", seed=0, retries=3).act(windows, decoder)
    g0, g3 = _gain(windows, first, decoder), _gain(windows, again, decoder)
    losing = g0 <= 0
    assert losing.sum() >= 8  # the case the retries are for
    # the first draw is the same (same seed): where it gained, the same stroke; elsewhere never worse
    assert torch.equal(again[~losing], first[~losing])
    assert torch.all(g3 >= g0 - 1e-7)
    assert (g3[losing] > g0[losing]).sum() >= 2
    assert make_agent("policy", proposals=4, retries=2).retries == 2
    with pytest.raises(ValueError, match="retries"):
        PolicyAgent(actor, proposals=4, retries=-1)


def test_the_benchmark_search_retries_and_counts_its_candidates():
    actor, decoder = tiny_actor(), ActionDecoder(41, 20, (1.0, 12.0))
    windows = _nearly_painted()
    td = windows.select("canvas", "target", "position").clone()
    td["observation"] = build_observation(td["canvas"], td["target"], td["position"])
    plain = proposal_policy(actor, 4, retries=0, seed=0)
    retried = proposal_policy(actor, 4, retries=3, seed=0)
    g0 = plain(td.clone())["search_gain"][:, 0]
    g3 = retried(td.clone())["search_gain"][:, 0]
    assert torch.all(g3 >= g0) and torch.any(g3 > g0)
    assert plain.scored == 4 * 32 and retried.scored > 4 * 32 and retried.states == 32
    assert proposal_policy(actor, 1) is actor  # K = 1: the actor itself
    assert proposal_policy(actor, 1, retries=3) is actor  # retries search among proposals: K > 1 only
    with pytest.raises(ValueError, match="near=0"):
        SearchPolicy(actor, decoder, retries=1, near=0.1)


def test_retries_reach_the_commands(tmp_path):
    from paint_rl.cli import main

    out = tmp_path / "eval.json"
    argv = ["evaluate", "paint_rl/assets/policy.pt", "--out", str(out), "--n", "4", "--max-steps", "2"]
    assert main([*argv, "--proposals", "4", "--retries", "2", "--greedy", "16"]) == 0
    report = json.loads(out.read_text())
    assert report["retries"] == 2 and report["greedy_k"] == 16
    # the greedy reference row: scored on the same sets, far above random strokes
    for b in ("benchmark1", "benchmark2"):
        assert report["greedy"][f"{b}/score"] > report["random"][f"{b}/score"] + 10
    assert set(report["seconds"]) == {"4", "greedy"}
    assert main(argv) == 0 and "greedy" not in json.loads(out.read_text())  # not run unless asked
    for bad in (["--retries", "-1"], ["--greedy", "-1"]):
        with pytest.raises(SystemExit) as exc:
            main(["evaluate", "ckpt.pt", "--out", "e.json", *bad])
        assert exc.value.code == 2


def test_the_search_seed_moves_only_the_searches(tmp_path):
    from paint_rl.cli import main

    argv = ["evaluate", "paint_rl/assets/policy.pt", "--n", "6", "--max-steps", "4", "--proposals", "1,4"]
    reports = {}
    for name, extra in {
        "a": ["--search-seed", "3"],
        "b": ["--search-seed", "3"],
        "c": ["--search-seed", "4"],
    }.items():
        out = tmp_path / f"{name}.json"
        assert main([*argv, "--greedy", "8", "--out", str(out), *extra]) == 0
        reports[name] = json.loads(out.read_text())
    a, b, c = reports["a"], reports["b"], reports["c"]
    assert a["search_seed"] == 3 and c["search_seed"] == 4
    assert a["proposals"] == b["proposals"] and a["greedy"] == b["greedy"]  # the same seed repeats
    # another seed: the deterministic policy (K = 1) and random strokes are the same, the searches not
    assert c["proposals"]["1"] == a["proposals"]["1"] and c["random"] == a["random"]
    assert c["proposals"]["4"] != a["proposals"]["4"] and c["greedy"] != a["greedy"]
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "ckpt.pt", "--out", "e.json", "--search-seed", "-1"])
    assert exc.value.code == 2


def test_the_stop_rule_reaches_the_painter_commands(tmp_path):
    from PIL import Image

    from paint_rl.cli import main
    from tests.conftest import synthetic_images

    image = tmp_path / "in.png"
    Image.fromarray(synthetic_images(1, size=96, seed=4)[0]).save(image)
    base = ["paint", str(image), "--agent", "policy", "--strokes", "60", "--no-gif", "--no-progress"]
    assert main([*base, "--stop", "critic", "--out", str(tmp_path / "critic")]) == 0
    assert main([*base, "--stop-ratio", "0.5", "--out", str(tmp_path / "gain")]) == 0
    critic = json.loads((tmp_path / "critic" / "metrics.json").read_text())["learned_search"]
    gain = json.loads((tmp_path / "gain" / "metrics.json").read_text())["learned_search"]
    assert critic["stop"] == "critic" and (gain["stop"], gain["stop_ratio"]) == ("gain", 0.5)
    for bad in (["--stop", "value"], ["--stop-ratio", "-1"], ["--stop-ratio", "nan"]):
        with pytest.raises(SystemExit) as exc:
            main([*base, *bad, "--out", str(tmp_path / "bad")])
        assert exc.value.code == 2
    assert not (tmp_path / "bad").exists()


def test_the_greedy_search_in_windows_takes_the_same_rule(tmp_path):
    from PIL import Image

    from paint_rl.cli import main
    from paint_rl.painter.agents import GreedyAgent, keeps_gaining
    from tests.conftest import synthetic_images

    gain = torch.tensor([-1.0, 0.0, 0.05, 0.2, 1.0, 2.75])  # mean of the clamped gains: 0.666
    assert keeps_gaining(gain, 0.0).tolist() == [False, False, True, True, True, True]
    assert keeps_gaining(gain, 0.5).tolist() == [False, False, False, False, True, True]
    windows, decoder = _windows(24, seed=2), ActionDecoder(41, 20, (1.0, 12.0))
    _, keep0 = GreedyAgent(k=16, seed=0).act(windows, decoder)
    _, keep5 = GreedyAgent(k=16, seed=0, stop_ratio=1.0).act(windows, decoder)  # same draws
    assert bool((keep5 <= keep0).all()) and int(keep5.sum()) < int(keep0.sum())
    assert GreedyAgent().decline_penalty is None and GreedyAgent(stop_ratio=0.1).decline_penalty == 1.0
    with pytest.raises(ValueError, match="stop_ratio"):
        GreedyAgent(stop_ratio=-0.1)
    image = tmp_path / "in.png"
    Image.fromarray(synthetic_images(1, size=96, seed=4)[0]).save(image)
    base = ["paint", str(image), "--agent", "greedy-window", "--strokes", "60", "--no-gif", "--no-progress"]
    assert main([*base, "--out", str(tmp_path / "plain")]) == 0
    assert main([*base, "--stop-ratio", "0.1", "--out", str(tmp_path / "ratio")]) == 0
    assert json.loads((tmp_path / "plain" / "metrics.json").read_text())["stop_ratio"] == 0.0
    assert json.loads((tmp_path / "ratio" / "metrics.json").read_text())["stop_ratio"] == 0.1
