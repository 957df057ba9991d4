"""How varied are a painter's strokes? Per-dimension spread of the actions over many states.

"The policy lays same-size, mid-width dabs everywhere": this measures it. For each checkpoint
(and the greedy search, k = 64), the first action on ``--n`` start states cut from the *training*
images (both start kinds; never the benchmark images) is decoded, and the table gives, per action
dimension, the mean and the standard deviation over states, plus the one-step gain of that action
(loss decrease x 1e3, own colour for the policies). Prints a Markdown table, writes JSON.

    PYTHONPATH=. python bench/action_spread.py outputs/item3/ssl_best paint_rl/assets/policy.pt \
        --out outputs/bench/action_spread.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", help="checkpoint files or run folders")
    parser.add_argument("--n", type=int, default=512, help="start states per kind")
    parser.add_argument("--seed", type=int, default=99)
    parser.add_argument("--out", default="outputs/bench/action_spread.json")
    args = parser.parse_args()
    torch.set_num_threads(1)

    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from paint_rl.envs.benchmarks import make_benchmark
    from paint_rl.envs.data import ImageSource
    from paint_rl.envs.greedy import greedy_actions
    from paint_rl.envs.observation import build_observation
    from paint_rl.envs.sim import ActionDecoder
    from paint_rl.learn.search_bc import score_actions
    from paint_rl.train.checkpoint import load_policy

    train = ImageSource.builtin().split()[0]
    sets = [make_benchmark(k, args.n, args.seed, train) for k in (1, 2)]
    canvas = torch.cat([s.canvas for s in sets])
    target = torch.cat([s.target for s in sets])
    position = torch.cat([s.position for s in sets])
    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    obs = build_observation(canvas, target, position)

    painters = {}
    for path in args.checkpoints:
        actor, _, _ = load_policy(path)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            painters[str(path)] = actor(TensorDict(observation=obs, batch_size=[obs.shape[0]]))["action"]
    painters["greedy k=64"] = greedy_actions(
        canvas, target, position, decoder, k=64, generator=torch.Generator().manual_seed(0)
    )[0]

    names = ("dh", "dw", "width", "r", "g", "b")
    rows = {}
    for name, action in painters.items():
        gain = score_actions(canvas, target, position, action[:, None], decoder, colors="own")[0][:, 0]
        rows[name] = {
            "mean": action.mean(0).tolist(),
            "std": action.std(0).tolist(),
            "gain_x1e3": 1e3 * float(gain.mean()),
        }
    print("| painter | " + " | ".join(f"{n} mean / std" for n in names) + " | gain x1e3 |")
    print("| --- |" + " ---: |" * (len(names) + 1))
    for name, r in rows.items():
        cells = " | ".join(f"{m:.2f} / {s:.2f}" for m, s in zip(r["mean"], r["std"], strict=True))
        print(f"| {name} | {cells} | {r['gain_x1e3']:.2f} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"n": args.n, "seed": args.seed, "rows": rows}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
