"""One update of search-improved cloning with gain ascent: the losses from separate actor passes
against the losses from one pass (``SearchCloneLoss(gain=...)``, what ``algo=search`` runs).

Both variants take the same Adam steps (cloning NLL + critic regression + gain ascent, gradient
clipping) on the same minibatches of replay states shaped like the trainer's (``search_batch_size``
256, stacked 12 x 41 x 41 observations), with the paper's CNN actor and critic. The variants
alternate in rounds, so that a busy machine slows both alike; the table gives the median update
time of each and their ratio.

    PYTHONPATH=. python bench/search_update.py [--batch 256] [--updates 40] [--rounds 5] [--threads 1]
        [--out outputs/bench/search_update.json]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict


def batch_of(n: int, gen: torch.Generator) -> TensorDict:
    return TensorDict(
        observation=torch.rand(n, 12, 41, 41, generator=gen),
        search_action=torch.rand(n, 6, generator=gen),
        value_target=torch.rand(n, 1, generator=gen),
        canvas=torch.rand(n, 3, 41, 41, generator=gen),
        target=torch.rand(n, 3, 41, 41, generator=gen),
        position=torch.rand(n, 2, generator=gen) * 40,
        initial_loss=torch.full((n, 1), 0.1),
        batch_size=[n],
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256, help="samples per update")
    parser.add_argument("--updates", type=int, default=40, help="updates per variant and round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="outputs/bench/search_update.json")
    args = parser.parse_args()
    from _report import write_json  # a sibling of this script

    torch.set_num_threads(args.threads)

    from paint_rl.learn.gain import GainAscentLoss
    from paint_rl.learn.models import make_models
    from paint_rl.learn.search_bc import SearchCloneLoss, decoder_for

    torch.manual_seed(0)
    actor, critic = make_models((12, 41, 41))
    decoder = decoder_for(41)
    gain = GainAscentLoss(actor, decoder, weight=100.0, hinge=10.0)
    separate = SearchCloneLoss(actor, critic)
    fused = SearchCloneLoss(actor, critic, gain=gain)
    params = list(actor.parameters()) + list(critic.parameters())
    opt = torch.optim.Adam(params, lr=1e-5)
    gen = torch.Generator().manual_seed(0)
    batches = [batch_of(args.batch, gen) for _ in range(8)]

    def step_separate(batch):
        out = separate(batch)
        return out["loss_bc"] + out["loss_value"] + gain(batch)["loss_gain"]

    def step_fused(batch):
        out = fused(batch)
        return out["loss_bc"] + out["loss_value"] + out["loss_gain"]

    def timed(step) -> float:
        t0 = time.perf_counter()
        for i in range(args.updates):
            loss = step(batches[i % len(batches)])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 0.5)
            opt.step()
        return (time.perf_counter() - t0) / args.updates

    variants = {"separate passes (BCLoss + GainAscentLoss)": step_separate, "one actor pass": step_fused}
    for step in variants.values():  # warm-up
        args_updates, args.updates = args.updates, 3
        timed(step)
        args.updates = args_updates
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, step in variants.items():
            times[name].append(timed(step))
    medians = {name: statistics.median(t) for name, t in times.items()}
    base = medians["separate passes (BCLoss + GainAscentLoss)"]
    print(f"| variant | ms per update (median of {args.rounds}) | updates/s | speed-up |")
    print("| --- | ---: | ---: | ---: |")
    rows = []
    for name, t in medians.items():
        rows.append({"variant": name, "seconds_per_update": t, "speedup": base / t, "all": times[name]})
        print(f"| {name} | {1e3 * t:.1f} | {1 / t:.1f} | {base / t:.2f}x |")
    meta = {"batch": args.batch, "updates": args.updates, "rounds": args.rounds, "threads": args.threads}
    write_json(args.out, {**meta, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
