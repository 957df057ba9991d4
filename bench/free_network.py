"""How far the learned painter's time could fall with a network that costs nothing: a bound.

Issue 12's runtime target asks the policy painter for at most half the windowed greedy search's
painting time (``bench/runtime_target.py``). A smaller network distilled from the policy would
cut only the network's pass. This bench measures the most any such network could give: each
painting is done three times, with the same target, strokes, painter config and seeds:

1. ``policy``: the policy as ``paint-rl paint --agent policy`` runs it (K proposals), its
   network's outputs (the proposal distribution of every batch step) recorded;
2. ``replayed``: the same agent again, its network's outputs replayed from the recording instead
   of computed. Everything else (observations, drawing and scoring the proposals, the gain rule,
   the painter's own work) runs as before, and the painting is checked to be the same to the last
   bit, so the time is the policy painter's with a network that is free;
3. ``greedy-window``: the reference (k = 64).

Per case it prints each painter's mean painting time, the network's share of the policy's time,
and the median time ratios ``policy / greedy`` and ``replayed / greedy``: if the second is above
0.5, no network, however small, meets the target on that case. From target to target the windowed
search paints first, second or last in turn (the replay always after its recording). JSON
(``--out``) holds every painting's time.

Cases as ``bench/runtime_target.py``'s: ``sample`` (the bundled sample, ``--sample-strokes``,
``--pairs`` times) and ``patches`` (``--n`` Table 3 patches of ``--size`` px cut from ``--images``,
``--patch-strokes`` each).

    PYTHONPATH=. python bench/free_network.py [--cases sample,patches] [--pairs 3] [--images DIR]
        [--n 12] [--checkpoint PATH] [--proposals K] [--threads 1] [--out outputs/bench/free_network.json]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch
from _report import write_json
from runtime_target import add_case_arguments, case_targets, check_cases, painters

NAMES = ("policy", "replayed", "greedy-window")


@contextlib.contextmanager
def network_tape(mode: str, tape: list):
    """Within the block the policy's network outputs (:func:`paint_rl.learn.search_bc.actor_params`,
    what the learned search calls once a batch step) are appended to ``tape`` (``mode="record"``)
    or taken from it in order without running the network (``mode="replay"``)."""
    from paint_rl.learn import search_bc

    computed = search_bc.actor_params
    position = iter(range(len(tape)))

    def record(actor, observation):
        out = computed(actor, observation)
        tape.append(out.clone())
        return out

    def replay(actor, observation):
        out = tape[next(position)]
        if out.batch_size[0] != observation.shape[0]:
            raise RuntimeError("the replayed painting went another way than the recorded one")
        return out

    search_bc.actor_params = record if mode == "record" else replay
    try:
        yield
    finally:
        search_bc.actor_params = computed


def paint_three(target: torch.Tensor, strokes: int, config, seed: int, first: int, checkpoint, proposals):
    """The three paintings of one target (``first`` 0, 1, 2: the search paints last, second, first):
    their seconds and qualities."""
    from paint_rl.painter.metrics import image_metrics
    from paint_rl.painter.painter import Painter

    makers = painters(None, checkpoint, proposals)
    tape: list = []
    order = [NAMES[(first + i) % 3] for i in range(3)]
    if order.index("replayed") < order.index("policy"):  # the replay needs the recording first
        a, b = order.index("replayed"), order.index("policy")
        order[a], order[b] = order[b], order[a]
    images, out = {}, {"order": order}
    for name in order:
        agent = makers["greedy-window" if name == "greedy-window" else "policy"](seed)
        mode = {"policy": "record", "replayed": "replay"}.get(name)
        with network_tape(mode, tape) if mode else contextlib.nullcontext():
            result = Painter(agent, config, seed=seed).paint(target, strokes)
        images[name] = result.image
        m = image_metrics(result.image, result.target, initial_loss=result.initial_loss)
        out[name] = {
            "seconds": result.seconds,
            "strokes": len(result.strokes),
            "cumulative_reward": m["cumulative_reward"],
            "psnr": m["psnr"],
        }
    if not torch.equal(images["policy"], images["replayed"]):
        raise RuntimeError("the replayed painting differs from the recorded one")
    out["network_calls"] = len(tape)
    greedy = out["greedy-window"]["seconds"]
    out["ratio"] = out["policy"]["seconds"] / greedy
    out["ratio_free"] = out["replayed"]["seconds"] / greedy
    return out


def summarise(case: str, runs: list[dict]) -> dict:
    row = {"case": case, "paintings": len(runs)}
    for name in NAMES:
        row[f"{name}/seconds"] = statistics.fmean(r[name]["seconds"] for r in runs)
    row["network_share"] = 1 - row["replayed/seconds"] / row["policy/seconds"]
    for key in ("ratio", "ratio_free"):
        row[f"{key}_median"] = statistics.median(r[key] for r in runs)
        row[f"{key}_min"] = min(r[key] for r in runs)
        row[f"{key}_max"] = max(r[key] for r in runs)
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_case_arguments(parser, pairs=3, n=12)
    parser.add_argument("--checkpoint", default=None, help="the policy (default: the bundled policy)")
    parser.add_argument("--proposals", type=int, default=None, help="its K (default: the painter's)")
    parser.add_argument("--out", default="outputs/bench/free_network.json")
    args = parser.parse_args()
    cases = check_cases(parser, args)
    if args.proposals is not None and args.proposals < 2:
        parser.error("--proposals must be >= 2 (the replay stands in for the learned search's network call)")
    torch.set_num_threads(args.threads)
    from paint_rl.cli.allocator import tune_allocator

    tuned = tune_allocator()
    from paint_rl.painter.agents import DEFAULT_PROPOSALS, PolicyAgent
    from paint_rl.painter.painter import PainterConfig

    if args.proposals is None and DEFAULT_PROPOSALS < 2:
        parser.error("the painter's default K is 1: give --proposals K >= 2")
    config = PainterConfig.for_policy(PolicyAgent.from_checkpoint(args.checkpoint).options, polish=0)
    start = time.perf_counter()
    rows, detail = [], {}
    for case in cases:
        runs = []
        for i, name, target, strokes, seed in case_targets(case, args):
            run = paint_three(target, strokes, config, seed, i % 3, args.checkpoint, args.proposals)
            runs.append({"index": i, "image": name, **run})
            print(
                f"{case} {i + 1}/{args.pairs if case == 'sample' else args.n} ({name}): ratio {run['ratio']:.3f}, "
                f"with the network free {run['ratio_free']:.3f}",
                flush=True,
            )
        rows.append(summarise(case, runs))
        detail[case] = runs
    print(
        "\n| case | paintings | policy s | replayed s | greedy s | network share | ratio | ratio, network free |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | --- | --- |")
    for r in rows:
        print(
            f"| {r['case']} | {r['paintings']} | {r['policy/seconds']:.2f} | {r['replayed/seconds']:.2f} | "
            f"{r['greedy-window/seconds']:.2f} | {100 * r['network_share']:.1f} % | "
            f"{r['ratio_median']:.3f} ({r['ratio_min']:.3f} to {r['ratio_max']:.3f}) | "
            f"{r['ratio_free_median']:.3f} ({r['ratio_free_min']:.3f} to {r['ratio_free_max']:.3f}) |"
        )
    write_json(
        args.out,
        {
            "threads": args.threads,
            "malloc_tuned": tuned,
            "seed": args.seed,
            "checkpoint": args.checkpoint,
            "proposals": args.proposals,
            "images": args.images,
            "sample_strokes": args.sample_strokes,
            "patch_strokes": args.patch_strokes,
            "rows": rows,
            "runs": detail,
            "seconds": time.perf_counter() - start,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
