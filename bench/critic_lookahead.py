"""Whether a policy's critic can rank its proposals: the correlation, within each state, of the
critic's value of the state each proposal leaves with that proposal's exact gain.

A lookahead search ranks the proposals by ``reward + w * gamma * V(next)``
(``bench/proposal_temperature.py --value-weights``). That helps only if, among the strokes
proposed in one state, the critic values the better strokes' next states higher. This bench rolls
the learned search (K proposals at temperature 1, the best painted) out on validation patches of
the *training* images (``--images DIR``: another folder; never the benchmark sets), and at the
strokes ``--at`` prints the mean over states of the Pearson correlation between ``V(next)`` and the
gain of the K proposals. Positive: the critic agrees with the gain; negative: it prefers the
states a worse stroke leaves (more error left to remove is more return to come). Writes JSON.

    PYTHONPATH=. python bench/critic_lookahead.py [paint_rl/assets/policy.pt] [--k 8] [--n 200]
        [--strokes 30] [--at 1,5,10,20,30] [--images DIR] [--out outputs/bench/critic_lookahead.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import write_json  # noqa: E402


def within_state_correlation(gains: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Pearson correlation ``(B,)`` of each row of ``gains`` with the same row of ``values`` (``(B, K)``);
    0 where either row is constant."""
    g = gains - gains.mean(1, keepdim=True)
    v = values - values.mean(1, keepdim=True)
    denom = g.norm(dim=1) * v.norm(dim=1)
    return torch.where(denom > 0, (g * v).sum(1) / denom.clamp_min(1e-30), torch.zeros_like(denom))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", nargs="?", default=None, help="default: the bundled policy")
    parser.add_argument("--k", type=int, default=8, help="proposals per state (the mean included)")
    parser.add_argument("--n", type=int, default=200, help="validation patches per start kind")
    parser.add_argument("--seed", type=int, default=4321, help="seed of the validation patches")
    parser.add_argument("--strokes", type=int, default=30, help="strokes rolled out")
    parser.add_argument("--at", default="1,5,10,20,30", help="strokes at which the correlation is taken")
    parser.add_argument("--images", default=None, help="image folder/file to cut from")
    parser.add_argument("--out", default="outputs/bench/critic_lookahead.json")
    args = parser.parse_args()
    at = sorted({int(x) for x in args.at.split(",")})
    if args.k < 2 or args.n < 1 or not at or at[0] < 1 or at[-1] > args.strokes:
        parser.error("need --k >= 2, --n >= 1 and --at within 1 to --strokes")
    torch.set_num_threads(1)

    from paint_rl.envs.benchmarks import make_benchmark
    from paint_rl.envs.data import ImageSource
    from paint_rl.envs.observation import build_observation
    from paint_rl.learn.search_bc import actor_params, decoder_for, next_state_values, score_proposals
    from paint_rl.render.raster import render_strokes
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import BUNDLED_POLICY, load_policy

    path = args.checkpoint or BUNDLED_POLICY
    actor, critic, cfg = load_policy(path)
    if critic is None:
        parser.error(f"{path} has no critic")
    kwargs = env_stroke_kwargs(cfg["env"])
    decoder = decoder_for(41, kwargs)
    alpha = float(kwargs.get("alpha", 1.0))
    source = ImageSource.from_spec(args.images) if args.images else ImageSource.builtin().split()[0]
    generator = torch.Generator().manual_seed(0)
    report = {}
    for kind in (1, 2):
        bench = make_benchmark(kind, args.n, args.seed, source)
        canvas, target, position = bench.canvas.clone(), bench.target, bench.position.clone()
        rows = {}
        for stroke in range(1, args.strokes + 1):
            obs = build_observation(canvas, target, position)
            params = actor_params(actor, obs)
            gains, scored, _ = score_proposals(
                params,
                canvas,
                target,
                position,
                args.k,
                decoder,
                generator=generator,
                colors="optimal",
                brush=kwargs.get("brush"),
                alpha=alpha,
            )
            if stroke in at:
                values = next_state_values(
                    critic, canvas, target, position, scored, decoder, brush=kwargs.get("brush"), alpha=alpha
                )
                corr = within_state_correlation(gains, values)
                rows[stroke] = {
                    "correlation": float(corr.mean()),
                    "negative_share": float((corr < 0).float().mean()),
                }
            best = scored[torch.arange(gains.shape[0]), gains.argmax(1)]
            p0, p1, width, color = decoder(position, best, extent=canvas.shape[-1])
            canvas = render_strokes(canvas, p0, p1, width, color, alpha, brush=kwargs.get("brush"))
            position = p1
        report[f"val{kind}"] = rows

    print(f"\n{path}: K = {args.k}, {args.n} validation patches per start kind")
    print("| stroke | " + " | ".join(f"val{k}: mean correlation (share < 0)" for k in (1, 2)) + " |")
    print("| ---: | ---: | ---: |")
    for stroke in at:
        cells = [
            f"{report[f'val{k}'][stroke]['correlation']:+.3f} ({report[f'val{k}'][stroke]['negative_share']:.2f})"
            for k in (1, 2)
        ]
        print(f"| {stroke} | " + " | ".join(cells) + " |")
    write_json(
        args.out,
        {
            "checkpoint": str(path),
            "k": args.k,
            "n": args.n,
            "seed": args.seed,
            "images": args.images,
            "rows": report,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
