"""Where the deterministic policy loses its episodes: its strokes step by step, against the best of
64 uniform candidates in the same states.

The policy paints validation patches (both start kinds, cut from the training images or from
``--images``, never the benchmark sets) for 50 strokes **without** the critic condition, so every
step is seen. Per range of steps the table gives the share of its strokes that raise the loss
(each of those would end a benchmark episode from the fifth stroke on), the median reward of its
losing and winning strokes, the median reward of the best of 64 uniform candidates in the same
states (each in the better of its own and its least-squares colour), and the mean width and
displacement actions of its losing and winning strokes. Then the two scores: with the critic
condition (the episode ends at the first losing stroke from the fifth on) and without.

    PYTHONPATH=. python bench/late_strokes.py [CHECKPOINT ...] [--n 200] [--images DIR]
        [--out outputs/bench/late_strokes.json]
"""

from __future__ import annotations

import argparse

import torch

RANGES = ((0, 5), (5, 10), (10, 20), (20, 50))
STEPS = 50
T_MIN = 5


def _median(x: torch.Tensor) -> float:
    return float(x.median()) if x.numel() else float("nan")


def _mean(x: torch.Tensor) -> float:
    return float(x.mean()) if x.numel() else float("nan")


def rollout(actor, bench, kwargs: dict, candidates: int, seed: int) -> dict[str, torch.Tensor]:
    """Rewards ``(N, 50)`` of the deterministic policy, the best candidate's reward in the same
    states, and the width and displacement actions of its strokes."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    from paint_rl.envs.benchmarks import _tiny_bank
    from paint_rl.envs.painting_env import make_env
    from paint_rl.learn.search_bc import decoder_for, score_actions

    n = len(bench)
    env = make_env(n, max_steps=STEPS, critic_condition=False, references=_tiny_bank(bench), seed=0, **kwargs)
    state = TensorDict(target=bench.target, canvas=bench.canvas, position=bench.position, batch_size=[n])
    td = env.reset(state, set_state=True)
    decoder = decoder_for(bench.target.shape[-1], kwargs)
    gen = torch.Generator().manual_seed(seed)
    out: dict[str, list[torch.Tensor]] = {"reward": [], "best": [], "width": [], "move": []}
    for _ in range(STEPS):
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            td = actor(td)
        action = td["action"]
        cand = torch.rand((n, candidates, 6), generator=gen)
        gains, _ = score_actions(td["canvas"], td["target"], td["position"], cand, decoder, colors="both")
        out["best"].append(gains.max(1).values / td["initial_loss"].reshape(-1))
        out["width"].append(action[:, 2])
        out["move"].append((action[:, :2] - 0.5).norm(dim=1))
        td = env.step(td)
        out["reward"].append(td["next", "reward"][:, 0].clone())
        td = step_mdp(td)
    return {k: torch.stack(v, 1) for k, v in out.items()}


def summarise(r: dict[str, torch.Tensor]) -> dict:
    reward = r["reward"]
    lose = reward < 0
    late = lose[:, T_MIN - 1 :]  # the t-th stroke (t = 1, 2, ...) ends the episode when t >= t_min
    end = torch.where(
        late.any(1),
        late.float().argmax(1) + T_MIN - 1,
        torch.full_like(late[:, 0], STEPS - 1, dtype=torch.long),
    )
    cum = reward.cumsum(1)
    rows = []
    for lo, hi in RANGES:
        rr, ll = reward[:, lo:hi], lose[:, lo:hi]
        w, m = r["width"][:, lo:hi], r["move"][:, lo:hi]
        rows.append(
            {
                "steps": f"{lo + 1}-{hi}",
                "lose_share": float(ll.float().mean()),
                "losing_median": 100 * _median(rr[ll]),
                "winning_median": 100 * _median(rr[~ll]),
                "best64_median": 100 * _median(r["best"][:, lo:hi]),
                "width_lose": _mean(w[ll]),
                "width_win": _mean(w[~ll]),
                "move_lose": _mean(m[ll]),
                "move_win": _mean(m[~ll]),
            }
        )
    return {
        "score_critic": 100 * float(cum.gather(1, end[:, None]).mean()),
        "length_critic": float((end + 1).float().mean()),
        "score_all_50": 100 * float(cum[:, -1].mean()),
        "ranges": rows,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="*", default=[None], help="policies (default: the bundled one)")
    parser.add_argument("--n", type=int, default=200, help="validation patches per start kind")
    parser.add_argument("--seed", type=int, default=4321, help="seed of the validation patches")
    parser.add_argument(
        "--images", default=None, help="image folder/file to cut from (default: the training images)"
    )
    parser.add_argument(
        "--candidates", type=int, default=64, help="uniform candidates of the reference search"
    )
    parser.add_argument("--out", default="outputs/bench/late_strokes.json")
    args = parser.parse_args()
    from _report import write_json  # a sibling of this script

    torch.set_num_threads(1)

    from paint_rl.envs.benchmarks import make_benchmark
    from paint_rl.envs.data import ImageSource
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import load_policy

    source = ImageSource.from_spec(args.images) if args.images else ImageSource.builtin().split()[0]
    report = {}
    sets = {}  # the validation sets of each patch size, cut once for every checkpoint
    for path in args.checkpoints:
        actor, _, cfg = load_policy(path)
        kwargs = env_stroke_kwargs(cfg["env"])
        size = int(cfg.env.canvas_size)
        if size not in sets:
            sets[size] = [make_benchmark(kind, args.n, args.seed, source, patch_size=size) for kind in (1, 2)]
        entry = {}
        for (kind, start), bench in zip(((1, "another image"), (2, "blank")), sets[size], strict=True):
            s = summarise(rollout(actor, bench, kwargs, args.candidates, args.seed))
            entry[f"val{kind}"] = s
            print(
                f"\n{path or 'bundled policy'}, start from {start}: score {s['score_critic']:.2f} with the critic "
                f"condition (mean {s['length_critic']:.1f} strokes), {s['score_all_50']:.2f} after all 50 strokes"
            )
            print(
                "| strokes | losing share | losing median r % | winning median r % | best of "
                f"{args.candidates} median r % | width lose / win | move lose / win |"
            )
            print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
            for row in s["ranges"]:
                print(
                    f"| {row['steps']} | {row['lose_share']:.3f} | {row['losing_median']:.3f} | "
                    f"{row['winning_median']:.3f} | {row['best64_median']:.3f} | "
                    f"{row['width_lose']:.2f} / {row['width_win']:.2f} | {row['move_lose']:.2f} / {row['move_win']:.2f} |"
                )
        report[str(path)] = entry
    meta = {"n": args.n, "seed": args.seed, "images": args.images, "candidates": args.candidates}
    write_json(args.out, {**meta, "checkpoints": report})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
