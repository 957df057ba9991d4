"""One "SSL only" round, timed and scored: random rollouts -> relabel -> clone (+ value).

Prints a table (throughput of each stage, and the cumulative reward on held-out patches of the
random policy against the cloned actor) and writes JSON to ``--out``.

The actor and critic here are stand-ins with the paper's trunk shape (docs/design.md, section 3), built in
this script; the project's real models live in ``paint_rl.learn.models`` once merged.

    PYTHONPATH=. python bench/ssl_round.py --episodes 128 --epochs 5
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator

from paint_rl.envs.data import ImageSource, PatchBank
from paint_rl.envs.painting_env import make_env
from paint_rl.envs.policies import UniformPolicy
from paint_rl.learn.losses import make_bc_loss, ssl_phase
from paint_rl.learn.relabel import GoalRelabel, flatten_relabelled, relabel_trajectories
from paint_rl.learn.rollout import collect_trajectories


def trunk(out: int) -> nn.Module:
    """The paper's CNN on the stacked 12 x 41 x 41 observation."""
    return nn.Sequential(
        nn.Conv2d(12, 64, 8, stride=4),
        nn.ReLU(),
        nn.Conv2d(64, 64, 4, stride=2),
        nn.ReLU(),
        nn.Conv2d(64, 64, 3, stride=1),
        nn.ReLU(),
        nn.Flatten(),
        nn.LazyLinear(512),
        nn.ReLU(),
        nn.Linear(512, out),
    )


def make_actor_critic() -> tuple[ProbabilisticActor, ValueOperator]:
    module = TensorDictModule(
        nn.Sequential(trunk(12), NormalParamExtractor()), in_keys=["observation"], out_keys=["loc", "scale"]
    )
    actor = ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": 0.0, "high": 1.0},
    )
    critic = ValueOperator(trunk(1), in_keys=["observation"])
    with torch.no_grad():  # initialise the lazy layers
        dummy = torch.zeros(1, 12, 41, 41)
        actor.module[0].module[0](dummy)
        critic.module(dummy)
    return actor, critic


def score(env_kwargs: dict, policy, steps: tuple[int, ...], exploration: ExplorationType) -> dict[str, float]:
    """Mean cumulative reward (%) after ``k`` strokes, counting each episode up to its first done."""
    env = make_env(**env_kwargs)
    with torch.no_grad(), set_exploration_type(exploration):
        td = env.rollout(max(steps), policy, break_when_any_done=False)
    reward = td["next", "reward"][..., 0]
    done = td["next", "done"][..., 0]
    alive = torch.cat([torch.ones_like(done[:, :1]), ~done[:, :-1]], 1).cumprod(1).bool()
    cum = (reward * alive).cumsum(1)
    return {f"at_{k}": 100.0 * float(cum[:, k - 1].mean()) for k in steps}


def action_fit(actor, samples) -> dict:
    """BC NLL and per-dimension squared error of the deterministic action on relabelled samples."""
    with torch.no_grad():
        nll = float(make_bc_loss(actor)(samples)["loss_bc"])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            predicted = actor(samples.select("observation").clone())["action"]
    return {"nll": nll, "sq_error": ((predicted - samples["action"]) ** 2).mean(0).tolist()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=128)
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--max-steps", type=int, default=50)
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--start", choices=["blank", "image"], default="blank")
    p.add_argument(
        "--collect-critic-condition",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="stop the random rollouts on a negative reward after t_min (Algorithm 1's rollouts)",
    )
    p.add_argument("--eval-patches", type=int, default=128)
    p.add_argument("--eval-steps", type=int, default=50, help="episode length of the scored rollouts")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    p.add_argument("--out", default="outputs/bench/ssl_round.json")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    train_src, heldout_src = ImageSource.builtin().split()
    common = dict(start=args.start, critic_condition=True, t_min=5, max_steps=args.max_steps)
    env = make_env(
        args.envs,
        references=PatchBank.build(train_src, 2048, patch_size=41, seed=args.seed),
        seed=args.seed,
        **{**common, "critic_condition": args.collect_critic_condition},
    )
    heldout_bank = PatchBank.build(heldout_src, 1024, patch_size=41, seed=args.seed + 1)
    eval_kwargs = dict(
        batch_size=args.eval_patches,
        references=heldout_bank,
        seed=args.seed + 1,
        **{**common, "max_steps": args.eval_steps},
    )
    actor, critic = make_actor_critic()
    rows = []

    t = time.perf_counter()
    traj = collect_trajectories(env, None, args.episodes, gen)
    dt = time.perf_counter() - t
    frames = traj.numel()  # "cat" layout: the episodes back to back
    rows.append(("collect (random policy, Collector)", frames, dt))

    relabel = GoalRelabel.from_env(env, gamma=args.gamma)
    t = time.perf_counter()
    out = relabel.relabel_flat(traj)
    samples = flatten_relabelled(out, relabel)
    kept = int(out["next", "done"].sum())
    dt = time.perf_counter() - t
    rows.append(("relabel + flatten", frames, dt))
    # Held-out relabelled samples: fresh random rollouts on the held-out patches.
    heldout_env = make_env(
        args.envs,
        references=heldout_bank,
        seed=args.seed + 2,
        **{**common, "critic_condition": args.collect_critic_condition},
    )
    heldout = relabel_trajectories(
        collect_trajectories(heldout_env, None, max(args.episodes // 4, 1), gen), relabel.clone()
    )
    fit_before = action_fit(actor, heldout)

    metrics = ssl_phase(
        actor, critic, samples, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, generator=gen
    )
    rows.append(("ssl_phase (BC nll + value)", int(samples.shape[0]) * args.epochs, metrics["time/ssl_s"]))

    fit_after = action_fit(actor, heldout)
    steps = tuple(k for k in (10, 20, 50) if k <= args.eval_steps)
    scores = {
        "random": score(
            eval_kwargs, UniformPolicy(6, torch.Generator().manual_seed(7)), steps, ExplorationType.RANDOM
        ),
        "cloned (deterministic)": score(eval_kwargs, actor, steps, ExplorationType.DETERMINISTIC),
        "cloned (sampling)": score(eval_kwargs, actor, steps, ExplorationType.RANDOM),
    }

    print(f"{'stage':38s} {'frames':>8s} {'seconds':>8s} {'frames/s':>9s}")
    for name, n, sec in rows:
        print(f"{name:38s} {n:8d} {sec:8.2f} {n / sec:9.0f}")
    print(f"\nkept {kept} of {args.episodes} trajectories, {samples.shape[0]} samples")
    print(
        f"bc loss {metrics['train/bc_loss_first_epoch']:.3f} -> {metrics['train/bc_loss']:.3f}, "
        f"value loss {metrics['train/value_loss_first_epoch']:.5f} -> {metrics['train/value_loss']:.5f}"
    )
    print(
        f"\non {heldout.shape[0]} held-out relabelled samples (squared error per action dim: dh dw width r g b)"
    )
    for name, fit in (("before", fit_before), ("after", fit_after)):
        errs = " ".join(f"{e:.4f}" for e in fit["sq_error"])
        print(f"  {name:6s} bc nll {fit['nll']:8.3f}   deterministic action error {errs}")
    print(
        f"\ncumulative reward (%) on {args.eval_patches} held-out patches, start={args.start}, critic condition on"
    )
    print(f"{'policy':24s} " + " ".join(f"{'@' + str(k):>7s}" for k in steps))
    for name, s in scores.items():
        print(f"{name:24s} " + " ".join(f"{s[f'at_{k}']:7.2f}" for k in steps))

    result = {
        "args": vars(args),
        "threads": torch.get_num_threads(),
        "stages": [{"stage": n, "frames": f, "seconds": s, "frames_per_s": f / s} for n, f, s in rows],
        "kept": kept,
        "samples": int(samples.shape[0]),
        "metrics": metrics,
        "scores": scores,
        "heldout_samples": int(heldout.shape[0]),
        "heldout_fit_before": fit_before,
        "heldout_fit_after": fit_after,
    }
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2))
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
