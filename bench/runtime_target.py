"""The learned painter against the greedy search in windows, in pairs: quality and time ratio.

Issue 12's runtime target: the painter with the bundled policy at its defaults (``paint-rl paint
--agent policy``: K = 8 proposals, the gain rule) reaches at least the cumulative reward and PSNR
of the greedy search in windows (``--agent greedy-window``, k = 64) with the same strokes, in at
most half its painting time. One painting of each makes a pair: the same target, strokes, painter
config (the policy's stroke options, as ``paint-rl table3`` uses for every agent), window-sampler
seed and torch threads, painted one after the other in this process, the order alternating from
pair to pair so that neither painter always runs first. Painting time is the painter's own
(``seconds`` of its metrics: no loading, no outputs).

Cases:

* ``sample``: the bundled sample (``paint_rl/assets/sample.jpg``) with ``--sample-strokes``
  strokes (20,000, the README's command), ``--pairs`` times (the paintings are the same each time;
  only the clock differs).
* ``patches``: Table 3's protocol, ``--n`` seeded ``--size`` patches cut from ``--images`` (a folder
  or file; :func:`paint_rl.eval.table3.cut_patches`, as ``paint-rl table3``), ``--patch-strokes``
  strokes, one pair per patch.

The process's ``malloc`` is tuned as the ``paint-rl`` commands tune it
(:func:`paint_rl.cli.allocator.tune_allocator`); ``PAINT_RL_MALLOC=default`` measures with glibc's
defaults, under which the greedy search in windows pays page faults for about a quarter of its
time on the patches and the policy for no measurable share (docs/performance.md, "The allocator").

``--greedy-scales S`` and ``--greedy-scale-power P`` paint the windowed greedy search alone
under other painter scales or budget split (the policy keeps the defaults): the reference at a
config that suits it better, e.g. ``8,4,2,1`` and ``1`` on Table 3's patches.

``--proposals K`` paints the policy with K proposals instead of the default (1: its deterministic
stroke, e.g. with ``--checkpoint deterministic``).

``--stop-ratio R`` paints the policy with another ratio of its gain rule than the default (``paint-rl
paint --stop-ratio R``), e.g. 0, its fastest setting.

Per case it prints the mean quality of each painter, the median, lowest and highest time ratio
(policy / greedy) over the pairs, and whether the target holds (quality at least the greedy's,
median ratio at most 0.5); writes JSON (``--out``) with every pair.

    PYTHONPATH=. python bench/runtime_target.py [--cases sample,patches] [--pairs 5] [--checkpoint PATH]
        [--images DIR] [--n 24] [--max-images 12] [--threads 1] [--stop-ratio R] [--proposals K] [--no-coarse-floor]
        [--greedy-scales 8,4,2,1] [--greedy-scale-power 1] [--out outputs/bench/runtime_target.json]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from _report import write_json

from paint_rl.cli.paint import parse_scales
from paint_rl.envs.data import ImageSource

SAMPLE_STROKES = 20_000
PATCH_STROKES = 1000


def painters(stop_ratio: float | None = None, checkpoint: str | None = None, proposals: int | None = None):
    """``{name: agent factory}``: the policy (``checkpoint``, ``None``: the bundled one) as ``paint-rl
    paint`` runs it (``stop_ratio``: its gain rule's ratio, ``proposals``: its K, ``None``: the
    defaults), and the reference."""
    from paint_rl.painter.agents import DEFAULT_PROPOSALS, make_agent

    return {
        "policy": lambda seed: make_agent(
            "policy",
            checkpoint=checkpoint,
            policy_color="optimal",
            proposals=DEFAULT_PROPOSALS if proposals is None else proposals,
            stop_ratio=stop_ratio,
            seed=seed,
        ),
        "greedy-window": lambda seed: make_agent("greedy-window", seed=seed),
    }


def plain(config) -> dict:
    """A painter config as JSON: its fields, tuples as lists."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(config).items()}


def paint_pair(
    target: torch.Tensor,
    strokes: int,
    config,
    seed: int,
    first: str,
    stop_ratio: float | None = None,
    checkpoint: str | None = None,
    greedy_config=None,
    proposals: int | None = None,
) -> dict:
    """Paint ``target`` (``(3, H, W)`` in [0, 1]) with both painters, ``first`` first; the windowed
    greedy search under ``greedy_config`` if given (else ``config``, as the policy)."""
    from paint_rl.painter.metrics import image_metrics
    from paint_rl.painter.painter import Painter

    makers = painters(stop_ratio, checkpoint, proposals)
    order = [first, *(n for n in makers if n != first)]
    out = {"first": first}
    for name in order:
        used = greedy_config if name == "greedy-window" and greedy_config is not None else config
        painter = Painter(makers[name](seed), used, seed=seed)
        result = painter.paint(target, strokes)
        m = image_metrics(result.image, result.target, initial_loss=result.initial_loss)
        out[name] = {
            "cumulative_reward": m["cumulative_reward"],
            "psnr": m["psnr"],
            "strokes": len(result.strokes),
            "seconds": result.seconds,
            "scales": list(painter.scales),
        }
    out["ratio"] = out["policy"]["seconds"] / out["greedy-window"]["seconds"]
    return out


def summarise(case: str, pairs: list[dict]) -> dict:
    ratios = [p["ratio"] for p in pairs]
    row = {"case": case, "pairs": len(pairs)}
    for name in ("policy", "greedy-window"):
        for key in ("cumulative_reward", "psnr", "seconds"):
            row[f"{name}/{key}"] = statistics.fmean(p[name][key] for p in pairs)
    row["ratio_median"] = statistics.median(ratios)
    row["ratio_min"], row["ratio_max"] = min(ratios), max(ratios)
    row["quality_met"] = (
        row["policy/cumulative_reward"] >= row["greedy-window/cumulative_reward"]
        and row["policy/psnr"] >= row["greedy-window/psnr"]
    )
    row["time_met"] = row["ratio_median"] <= 0.5
    return row


def add_case_arguments(parser: argparse.ArgumentParser, *, pairs: int, n: int) -> None:
    """The cases' options, shared with ``bench/free_network.py``: which cases, the sample's
    paintings (``--pairs``, default ``pairs``), the patches (``--n``, default ``n``, cut from
    ``--images``), strokes, seed and torch threads."""
    parser.add_argument("--cases", default="sample,patches", help="comma list of sample, patches")
    parser.add_argument("--pairs", type=int, default=pairs, help="sample: paintings of each painter")
    parser.add_argument("--sample-strokes", type=int, default=SAMPLE_STROKES)
    parser.add_argument("--images", default=None, help="patches: folder or file to cut them from")
    parser.add_argument("--max-images", type=int, default=12, help="patches: the first M images by name")
    parser.add_argument("--n", type=int, default=n, help="patches: how many")
    parser.add_argument("--size", type=int, default=400, help="patches: side in pixels")
    parser.add_argument("--patch-strokes", type=int, default=PATCH_STROKES)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)


def check_cases(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[str]:
    """The cases asked for, or a usage error (exit 2) for an unknown case, patches without
    ``--images``, or ``--pairs`` / ``--n`` below 1."""
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    if set(cases) - {"sample", "patches"} or not cases:
        parser.error(f"--cases: sample and/or patches, got {args.cases!r}")
    if "patches" in cases and not args.images:
        parser.error("the patches case needs --images (a folder or file of images)")
    if args.pairs < 1 or args.n < 1:
        parser.error("--pairs and --n must be >= 1")
    return cases


def case_targets(case: str, args: argparse.Namespace):
    """``(index, name, target, strokes, seed)`` of each painting of a case: the bundled sample
    ``--pairs`` times (seed ``--seed`` each time), or ``--n`` patches cut from ``--images`` (seed
    ``--seed`` plus the patch's index)."""
    from paint_rl.envs.data import MAX_PIXELS
    from paint_rl.eval.table3 import cut_patches
    from paint_rl.painter.painter import _load_target

    if case == "sample":
        from paint_rl.cli.paint import SAMPLE_IMAGE

        target, _ = _load_target(SAMPLE_IMAGE, MAX_PIXELS)
        for i in range(args.pairs):
            yield i, "sample", target, args.sample_strokes, args.seed
    else:
        source = ImageSource.from_spec(args.images)
        source = source.subset(range(min(args.max_images, len(source))))
        for index, name, target in cut_patches(source, args.n, args.size, args.seed):
            yield index, name, target, args.patch_strokes, args.seed + index


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_case_arguments(parser, pairs=5, n=24)
    parser.add_argument(
        "--stop-ratio",
        type=float,
        default=None,
        help="the policy's gain-rule ratio (default: the painter's, paint_rl.painter.agents.DEFAULT_STOP_RATIO)",
    )
    parser.add_argument(
        "--checkpoint", default=None, help="the policy to paint with (default: the bundled policy)"
    )
    parser.add_argument(
        "--proposals",
        type=int,
        default=None,
        help="the policy's proposals K (default: the painter's, paint_rl.painter.agents.DEFAULT_PROPOSALS)",
    )
    parser.add_argument(
        "--no-coarse-floor",
        action="store_true",
        help="both painters without the coarsest scale's floor (paint-rl paint --no-coarse-floor)",
    )
    parser.add_argument(
        "--greedy-scales",
        type=parse_scales,
        default=None,
        help="the windowed greedy search alone with these scales, e.g. 8,4,2,1 (default: the painter's)",
    )
    parser.add_argument(
        "--greedy-scale-power",
        type=float,
        default=None,
        help="the windowed greedy search alone with this budget split (default: the painter's)",
    )
    parser.add_argument("--out", default="outputs/bench/runtime_target.json")
    args = parser.parse_args()
    cases = check_cases(parser, args)
    if args.proposals is not None and args.proposals < 1:
        parser.error("--proposals must be >= 1")
    if args.stop_ratio is not None and args.stop_ratio < 0:
        parser.error("--stop-ratio must be >= 0")
    torch.set_num_threads(args.threads)
    from paint_rl.cli.allocator import tune_allocator

    tuned = tune_allocator()  # as the paint-rl commands run (PAINT_RL_MALLOC=default: glibc's defaults)
    print(f"glibc malloc: {'tuned (paint_rl.cli.allocator)' if tuned else 'as it comes'}")

    from paint_rl.painter.agents import PolicyAgent
    from paint_rl.painter.painter import PainterConfig

    config = PainterConfig.for_policy(
        PolicyAgent.from_checkpoint().options, polish=0, coarse_floor=not args.no_coarse_floor
    )
    greedy_config = None
    if args.greedy_scales is not None or args.greedy_scale_power is not None:
        import dataclasses

        greedy_config = dataclasses.replace(
            config,
            scales=config.scales if args.greedy_scales is None else args.greedy_scales,
            scale_power=config.scale_power if args.greedy_scale_power is None else args.greedy_scale_power,
        )
    rows, detail = [], {}
    start = time.perf_counter()
    for case in cases:
        pairs = []
        for index, name, target, strokes, seed in case_targets(case, args):
            first = "policy" if index % 2 == 0 else "greedy-window"
            pair = paint_pair(
                target,
                strokes,
                config,
                seed,
                first,
                args.stop_ratio,
                args.checkpoint,
                greedy_config,
                args.proposals,
            )
            if case == "sample":
                pairs.append(pair)
                print(f"sample pair {index + 1}/{args.pairs}: ratio {pair['ratio']:.3f}", flush=True)
            else:
                pairs.append({"patch": index, "image": name, **pair})
                print(f"patch {index + 1}/{args.n} ({name}): ratio {pair['ratio']:.3f}", flush=True)
        rows.append(summarise(case, pairs))
        detail[case] = pairs

    print(
        "\n| case | pairs | policy: cum. reward, PSNR, s | greedy in windows | time ratio: median (range) | target |"
    )
    print("| --- | ---: | --- | --- | --- | --- |")
    for r in rows:
        met = (
            "met"
            if r["quality_met"] and r["time_met"]
            else ("quality met, time not" if r["quality_met"] else "quality not met")
        )
        print(
            f"| {r['case']} | {r['pairs']} | {r['policy/cumulative_reward']:.3f} %, {r['policy/psnr']:.2f} dB, "
            f"{r['policy/seconds']:.2f} | {r['greedy-window/cumulative_reward']:.3f} %, "
            f"{r['greedy-window/psnr']:.2f} dB, {r['greedy-window/seconds']:.2f} | "
            f"{r['ratio_median']:.3f} ({r['ratio_min']:.3f} to {r['ratio_max']:.3f}) | {met} |"
        )
    write_json(
        args.out,
        {
            "threads": args.threads,
            "malloc_tuned": tuned,
            "seed": args.seed,
            "stop_ratio": args.stop_ratio,
            "checkpoint": args.checkpoint,
            "proposals": args.proposals,
            "images": args.images,
            "sample_strokes": args.sample_strokes,
            "patch_strokes": args.patch_strokes,
            "config": plain(config),
            "greedy_config": None if greedy_config is None else plain(greedy_config),
            "rows": rows,
            "pairs": detail,
            "seconds": time.perf_counter() - start,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
