"""Which of the spatial mixture's cells the deterministic stroke should come from: on validation
patches (never the benchmark sets), the stroke painted at each step is the mean of

* ``argmax``: the chosen cell (the deterministic policy, K = 1: the same scores as
  ``bench/proposal_temperature.py --k 1``): the most likely one, or the highest-scoring one of the
  selection head (``model.pick``) where the actor has one;
* ``topM``: the best, by its exact one-step gain in its own colour, of the M cells ranked first
  (by the same scores);
* ``all``: the best of all the cells' means.

The gap between ``argmax`` and ``all`` is what a perfect cell choice would add to the
deterministic policy without drawing a single sample (``algo.search_cell_weight`` trains the
logits towards it; ``docs/search.md``). Prints a table per checkpoint, writes JSON.

    PYTHONPATH=. python bench/cell_choice.py outputs/s19/prior_D [more checkpoints] [--modes argmax,top3,all]
        [--n 200] [--seed 4321] [--images DIR] [--out outputs/bench/cell_choice.json]
"""

from __future__ import annotations

import argparse

import torch
from _report import write_json


def cell_policy(actor, decoder, mode: str):
    """An env policy painting, per state, the mean of the cell ``mode`` picks (see the module)."""
    from paint_rl.learn.models import squash
    from paint_rl.learn.search_bc import actor_params, score_actions

    @torch.no_grad()
    def policy(td):
        params = actor_params(actor, td["observation"])
        loc = params["loc"]  # (B, G, 6)
        logits = params.get("pick", params["logits"])  # (B, G): the scores the deterministic action ranks by
        if mode == "argmax":
            index = logits.argmax(-1, keepdim=True)
        elif mode == "all":
            index = torch.arange(logits.shape[-1], device=logits.device).expand_as(logits)
        else:
            index = logits.topk(min(int(mode[3:]), logits.shape[-1]), -1).indices
        cand = squash(loc.gather(1, index[..., None].expand(*index.shape, loc.shape[-1])))
        gains, _ = score_actions(td["canvas"], td["target"], td["position"], cand, decoder, colors="own")
        td["action"] = cand[torch.arange(cand.shape[0]), gains.argmax(-1)]
        return td

    return policy


def check_modes(text: str) -> list[str]:
    modes = [m.strip() for m in text.split(",") if m.strip()]
    for m in modes:
        if m not in ("argmax", "all") and not (m.startswith("top") and m[3:].isdigit() and int(m[3:]) >= 1):
            raise SystemExit(f"--modes: argmax, all or topM (M >= 1), got {m!r}")
    if not modes:
        raise SystemExit("--modes: at least one mode")
    return modes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", help="spatial-mixture runs or checkpoints")
    parser.add_argument("--modes", default="argmax,top3,all")
    parser.add_argument("--n", type=int, default=200, help="validation patches per start kind")
    parser.add_argument("--seed", type=int, default=4321, help="seed of the validation patches")
    parser.add_argument("--images", default=None, help="image folder/file (default: the training images)")
    parser.add_argument("--out", default="outputs/bench/cell_choice.json")
    args = parser.parse_args()
    modes = check_modes(args.modes)
    torch.set_num_threads(1)

    from paint_rl.envs.benchmarks import evaluate_benchmarks, make_validation_sets
    from paint_rl.envs.data import ImageSource
    from paint_rl.learn.search_bc import decoder_for
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import load_policy

    source = ImageSource.from_spec(args.images) if args.images else ImageSource.builtin().split()[0]
    sets = make_validation_sets(source, args.n, args.seed)
    report = {}
    print(f"{'checkpoint':40} {'mode':>7} {'val1':>7} {'val2':>7} {'len1':>6} {'len2':>6}")
    for path in args.checkpoints:
        actor, _, cfg = load_policy(path)
        if cfg["model"]["name"] != "spatial":
            raise SystemExit(f"{path}: not a spatial-mixture policy (model.name={cfg['model']['name']})")
        kwargs = env_stroke_kwargs(cfg["env"])
        decoder = decoder_for(int(sets[0].target.shape[-1]), kwargs)
        report[str(path)] = {}
        for mode in modes:
            s = evaluate_benchmarks(
                cell_policy(actor, decoder, mode), sets, report_steps=(), env_kwargs=kwargs
            )
            report[str(path)][mode] = s
            print(
                f"{str(path)[-40:]:40} {mode:>7} {s['val1/score']:7.2f} {s['val2/score']:7.2f} "
                f"{s['val1/length']:6.1f} {s['val2/length']:6.1f}",
                flush=True,
            )
    write_json(args.out, {"n": args.n, "seed": args.seed, "images": args.images, "checkpoints": report})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
