"""Learned search at K proposals with the policy's scale multiplied by a temperature, on validation
patches of the *training* images (never the benchmark sets): a model-selection check.

Prints, per checkpoint, the policy's mean scale per action dimension and the validation scores
(both start kinds) and candidates scored per stroke, per K, temperature, retries and sampling
(``--sampling iid,orthogonal``: independent samples or orthogonal antithetic pairs), the mean over
``--seeds`` (each seed's scores are in the JSON's ``runs``); writes JSON.
``--value-weights`` adds a one-stroke lookahead: the proposals ranked by their reward plus the
checkpoint critic's discounted value of the canvas each would leave (one critic pass per
proposal). ``--images DIR`` cuts the validation patches from a folder of images that training
never saw instead (a check of how a policy carries over to new images, still without the
benchmark sets).

    PYTHONPATH=. python bench/proposal_temperature.py paint_rl/assets/policy.pt outputs/item3/ssl_best \
        [--k 1,8] [--temperatures 1,3,10] [--retries 0,3] [--value-weights 0,0.1] [--sampling iid,orthogonal] \
        [--seeds 0,1,2] [--n 100] [--images DIR] \
        [--out outputs/bench/proposal_temperature.json]
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import torch


def searches(args, k: int, has_critic: bool) -> list[tuple[int, float]]:
    """The ``(retries, value weight)`` pairs to evaluate at ``k`` proposals: every retry count with
    the gain alone, then every positive value weight without retries (a critic's score has no
    "every proposal loses" to retry on)."""
    if k == 1:
        return [(0, 0.0)]
    weights = [float(x) for x in args.value_weights.split(",")]
    if any(w < 0 for w in weights):
        raise SystemExit(f"--value-weights must be >= 0, got {args.value_weights}")
    if any(w > 0 for w in weights) and not has_critic:
        raise SystemExit("--value-weights > 0 needs a checkpoint with a critic")
    pairs = [(int(r), 0.0) for r in args.retries.split(",")] if 0.0 in weights else []
    return pairs + [(0, w) for w in weights if w > 0]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--k", default="8", help="proposals, a comma list (1: the deterministic policy)")
    parser.add_argument("--temperatures", default="1,3,10")
    parser.add_argument(
        "--retries",
        default="0",
        help="comma list: where no proposal gains, draw K more, up to this many times",
    )
    parser.add_argument(
        "--value-weights",
        default="0",
        help="comma list: score = gain / initial loss + w * gamma * V(next) with the checkpoint's critic "
        "(0: the gain alone, as the painter scores; w > 0 takes no retries)",
    )
    parser.add_argument("--gamma", type=float, default=0.99, help="discount of the critic's value")
    parser.add_argument(
        "--sampling", default="iid", help="comma list of how the samples are drawn: iid, orthogonal"
    )
    parser.add_argument(
        "--seeds",
        default="0",
        help="comma list of the searches' seeds: each search runs once per seed, the scores averaged",
    )
    parser.add_argument("--n", type=int, default=100, help="validation patches per start kind")
    parser.add_argument("--seed", type=int, default=4321, help="seed of the validation patches")
    parser.add_argument(
        "--images", default=None, help="image folder/file to cut from (default: the training images)"
    )
    parser.add_argument("--out", default="outputs/bench/proposal_temperature.json")
    args = parser.parse_args()
    torch.set_num_threads(1)

    from paint_rl.envs.benchmarks import evaluate_benchmarks, make_validation_sets
    from paint_rl.envs.data import ImageSource
    from paint_rl.envs.observation import build_observation
    from paint_rl.learn.search_bc import SAMPLINGS, policy_loc_scale, proposal_policy
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import load_policy

    samplings = args.sampling.split(",")
    if any(x not in SAMPLINGS for x in samplings):
        raise SystemExit(f"--sampling takes a comma list of {SAMPLINGS}, got {args.sampling}")
    seeds = [int(x) for x in args.seeds.split(",")]

    source = ImageSource.from_spec(args.images) if args.images else ImageSource.builtin().split()[0]
    sets = make_validation_sets(source, args.n, args.seed)
    report = {}
    for path in args.checkpoints:
        actor, critic, cfg = load_policy(path)
        kwargs = env_stroke_kwargs(cfg["env"])
        obs = build_observation(sets[0].canvas, sets[0].target, sets[0].position)
        _, scale = policy_loc_scale(actor, obs)
        # the spatial actor's scale is per cell, (N, G, 6): its mean over the cells too
        entry = {"scale": scale.reshape(-1, scale.shape[-1]).mean(0).tolist(), "scores": {}, "runs": {}}
        print(f"{path}: mean scale per dimension {[round(x, 3) for x in entry['scale']]}")
        for k in (int(x) for x in args.k.split(",")):
            for t in (float(x) for x in args.temperatures.split(",")) if k > 1 else (1.0,):
                for (r, w), sampling in itertools.product(searches(args, k, critic is not None), samplings):
                    runs = []
                    for seed in seeds if k > 1 else seeds[:1]:  # K = 1 draws nothing
                        policy = proposal_policy(
                            actor,
                            k,
                            env_kwargs=kwargs,
                            temperature=t,
                            sampling=sampling,
                            retries=r,
                            critic=critic if w > 0 else None,
                            value_weight=w,
                            gamma=args.gamma,
                            seed=seed,
                        )
                        scores = evaluate_benchmarks(policy, sets, report_steps=(), env_kwargs=kwargs)
                        per_state = policy.scored / max(policy.states, 1) if k > 1 else 1.0
                        runs.append([scores["val1/score"], scores["val2/score"], per_state])
                    name = f"K={k} T={t:g}" + (f" R={r}" if r else "") + (f" V={w:g}" if w else "")
                    name += f" {sampling}" if sampling != "iid" and k > 1 else ""
                    mean = [sum(col) / len(runs) for col in zip(*runs, strict=True)]
                    entry["scores"][name] = mean
                    entry["runs"][name] = runs
                    print(
                        f"  {name}: val1 {mean[0]:.2f}, val2 {mean[1]:.2f}, {mean[2]:.2f} candidates per "
                        f"stroke ({len(runs)} seed{'s' if len(runs) > 1 else ''})"
                    )
        report[str(path)] = entry
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "k": args.k,
                "n": args.n,
                "seed": args.seed,
                "seeds": seeds,
                "images": args.images,
                "checkpoints": report,
            },
            indent=2,
        )
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
