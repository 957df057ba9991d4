"""``paint-rl evaluate CHECKPOINT --out FILE``: score a checkpoint on the paper's two benchmarks (JSON, random baseline beside)."""

from __future__ import annotations

import argparse
import json
import logging
import time

from paint_rl.cli.options import add_sampling, count, positive
from paint_rl.envs.benchmarks import evaluate_benchmarks, make_benchmark
from paint_rl.envs.data import ImageSource
from paint_rl.envs.greedy import GreedyPolicy
from paint_rl.envs.policies import random_policy
from paint_rl.learn.search_bc import decoder_for, proposal_policy
from paint_rl.painter.agents import DEFAULT_SAMPLING
from paint_rl.train.builders import env_stroke_kwargs
from paint_rl.train.checkpoint import load_policy

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint",
        help="checkpoint file (.pt), run folder holding checkpoints/, or the name of a shipped "
        "policy: bundled (the painter's) or deterministic (the best at --proposals 1)",
    )
    parser.add_argument("--out", required=True, help="JSON file to write")
    parser.add_argument("--n", type=count(1), default=1000, help="patches per benchmark (default 1000)")
    parser.add_argument("--seed", type=count(0), default=1234, help="seed of the benchmark sets")
    parser.add_argument(
        "--search-seed",
        type=count(0),
        default=None,
        help="seed of the learned and greedy searches' random draws, apart from the sets (default: "
        "the learned search --seed, the greedy search 0, as before this option); several runs with "
        "different search seeds on the same sets show how much a score moves by the draws alone",
    )
    parser.add_argument("--max-steps", type=count(1), default=50, help="strokes per episode")
    parser.add_argument("--t-min", type=count(0), default=5, help="critic condition threshold")
    parser.add_argument(
        "--images", default=None, help="image folder/file to cut from (default: held-out built-ins)"
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--threads",
        type=count(0),
        default=None,
        help="torch CPU threads (default: as paint-rl paint, all cores when nothing else is running, "
        "else 1, so that evaluations run side by side do not oversubscribe the cores; 0: torch's default)",
    )
    parser.add_argument(
        "--proposals",
        default="1",
        help="learned search: score the best of K policy proposals (its mean among them), exactly; a "
        "comma list scores each K (default 1: the deterministic policy; 'policy' in the JSON is the first K)",
    )
    parser.add_argument(
        "--temperature",
        type=positive,
        default=1.0,
        help="learned search: draw the proposals with the policy's scale times this (default 1, as "
        "paint-rl paint and table3 since 2026-12-17 night; chosen on validation patches, docs/search.md)",
    )
    add_sampling(parser, DEFAULT_SAMPLING)
    parser.add_argument(
        "--retries",
        type=count(0),
        default=0,
        help="learned search: where no proposal lowers the loss, score K fresh ones, up to R times "
        "(default 0; the learned search's benchmark scores in docs/search.md use 3)",
    )
    parser.add_argument(
        "--greedy",
        type=count(0),
        default=0,
        metavar="K",
        help="also score the greedy search with K random candidates per stroke on the same sets, "
        "the reference the learned search is measured against (default 0: not run; 64 in the docs)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (the log lines stay)")


def parse_proposals(text: str) -> list[int]:
    """``"1,8"`` -> ``[1, 8]`` (each K >= 1)."""
    try:
        ks = [int(part) for part in str(text).split(",") if part.strip()]
    except ValueError as exc:
        raise ValueError(f"--proposals must be a comma list of integers, got {text!r}") from exc
    if not ks or any(k < 1 for k in ks):
        raise ValueError(f"--proposals must list integers >= 1, got {text!r}")
    return ks


def learned_search(
    actor,
    k: int,
    cfg,
    *,
    seed: int,
    temperature: float = 1.0,
    sampling: str = DEFAULT_SAMPLING,
    retries: int = 0,
    device: str = "cpu",
):
    """``proposal_policy`` for a checkpoint's actor with the checkpoint's env (``cfg.env``): the
    best of ``k`` proposals, scored exactly, searched again up to ``retries`` times where none
    gains (``k = 1``: the actor itself, whatever ``retries``)."""
    env_cfg = cfg["env"]
    return proposal_policy(
        actor,
        k,
        canvas_size=int(env_cfg["canvas_size"]),
        env_kwargs=env_stroke_kwargs(env_cfg),
        layout=env_cfg["layout"],
        size=int(env_cfg["obs_size"]),
        seed=seed,
        device=device,
        temperature=temperature,
        sampling=sampling,
        retries=retries,
    )


def run(args: argparse.Namespace) -> int:
    import torch

    from paint_rl.cli.paint import set_threads
    from paint_rl.render.files import check_writable, write_text_atomic

    # every check that needs no policy, before the evaluation (which may take an hour)
    ks = parse_proposals(getattr(args, "proposals", "1"))
    out = check_writable(args.out)
    set_threads(args)
    log.info("torch threads: %d", torch.get_num_threads())
    actor, _, cfg = load_policy(args.checkpoint, device=args.device)
    source = ImageSource.from_spec(args.images) if args.images else None
    size = int(cfg["env"]["canvas_size"])
    benchmarks = [make_benchmark(k, args.n, args.seed, source, patch_size=size) for k in (1, 2)]
    env_cfg = cfg["env"]
    common = dict(
        max_steps=args.max_steps,
        t_min=args.t_min,
        layout=env_cfg["layout"],
        obs_size=int(env_cfg["obs_size"]),
        device=args.device,
        env_kwargs=env_stroke_kwargs(env_cfg),
    )
    by_k, seconds = {}, {}
    search_seed = getattr(args, "search_seed", None)
    bar = None
    if not getattr(args, "no_progress", True):
        from paint_rl.render.progress import progress_bar

        # every policy scored, each on both sets: the K asked for, the random baseline, the greedy search
        scored = len(ks) + 1 + (1 if getattr(args, "greedy", 0) else 0)
        bar = progress_bar(scored * sum(len(b) for b in benchmarks), "patch", "evaluate")
        common["progress"] = bar.update
    report = {
        "checkpoint": str(args.checkpoint),
        "n": args.n,
        "seed": args.seed,
        "search_seed": search_seed,
        "max_steps": args.max_steps,
        "t_min": args.t_min,
        "temperature": getattr(args, "temperature", 1.0),
        "sampling": getattr(args, "sampling", DEFAULT_SAMPLING),
        "retries": getattr(args, "retries", 0),
        "threads": torch.get_num_threads(),
        "interrupted": False,
        "policy": None,
        "proposals": by_k,
    }
    try:
        for k in ks:
            policy = learned_search(
                actor,
                k,
                cfg,
                seed=args.seed if search_seed is None else search_seed,
                temperature=getattr(args, "temperature", 1.0),
                sampling=getattr(args, "sampling", DEFAULT_SAMPLING),
                retries=getattr(args, "retries", 0),
                device=args.device,
            )
            if bar is not None:
                bar.set_postfix_str(f"K={k}")
            t0 = time.perf_counter()
            by_k[str(k)] = evaluate_benchmarks(policy, benchmarks, **common)
            seconds[str(k)] = time.perf_counter() - t0
            report["policy"] = next(iter(by_k.values()))
            log.info(
                "proposals K=%d: benchmark 1 %.2f %%, benchmark 2 %.2f %% (%.1f s)",
                k,
                by_k[str(k)]["benchmark1/score"],
                by_k[str(k)]["benchmark2/score"],
                seconds[str(k)],
            )
        if bar is not None:
            bar.set_postfix_str("random")
        report["random"] = evaluate_benchmarks(random_policy(args.seed), benchmarks, **common)
        if getattr(args, "greedy", 0):
            if bar is not None:
                bar.set_postfix_str(f"greedy k={args.greedy}")
            t0 = time.perf_counter()
            kw = common["env_kwargs"]
            greedy = GreedyPolicy(
                decoder_for(size, kw),
                k=args.greedy,
                brush=kw.get("brush"),
                alpha=float(kw.get("alpha", 1.0)),
                seed=0 if search_seed is None else search_seed,
                device=args.device,
            )
            report["greedy"] = evaluate_benchmarks(greedy, benchmarks, **common)
            report["greedy_k"] = args.greedy
            seconds["greedy"] = time.perf_counter() - t0
    except KeyboardInterrupt:  # Ctrl-C: the scores finished so far are still written
        if not by_k:
            raise
        report["interrupted"] = True
        log.warning("interrupted: writing the %d score(s) finished (K = %s)", len(by_k), ", ".join(by_k))
    finally:
        if bar is not None:
            bar.close()
    report["seconds"] = seconds
    write_text_atomic(out, json.dumps(report, indent=2))
    for who in ("policy", "random", "greedy"):
        if who not in report:
            continue
        r = report[who]
        log.info(
            "%s: benchmark 1 %.2f %%, benchmark 2 %.2f %%", who, r["benchmark1/score"], r["benchmark2/score"]
        )
    log.info("wrote %s", out)
    return 130 if report["interrupted"] else 0
