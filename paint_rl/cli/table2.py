"""``paint-rl table2 SWEEP...``: the paper's Table 2 (and Fig. 3) from a sweep of training runs."""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

from paint_rl.cli.evaluate import learned_search, parse_proposals
from paint_rl.cli.options import add_sampling, count, positive
from paint_rl.envs.benchmarks import evaluate_benchmarks, make_benchmark
from paint_rl.envs.data import ImageSource
from paint_rl.envs.policies import random_policy
from paint_rl.eval.table2 import PAPER_TABLE2, find_runs, plot_fig3, scheme_of, table2_markdown
from paint_rl.painter.agents import DEFAULT_SAMPLING

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", help="sweep folders (or run folders) holding checkpoints/last.pt")
    parser.add_argument("--n", type=count(1), default=1000, help="patches per benchmark (default 1000)")
    parser.add_argument("--seed", type=count(0), default=4321, help="seed of the benchmark sets")
    parser.add_argument(
        "--images", default=None, help="images to cut the sets from (default: held-out built-ins)"
    )
    parser.add_argument(
        "--greedy-k", type=count(0), default=64, help="greedy painter: candidates per stroke (0: skip)"
    )
    parser.add_argument(
        "--proposals",
        default="1",
        help="also score every run as learned search: the best of K policy proposals per stroke, a comma "
        "list (default 1: the deterministic policy only; e.g. 1,8)",
    )
    parser.add_argument(
        "--temperature", type=positive, default=1.0, help="learned search: the proposals' scale times this"
    )
    add_sampling(parser, DEFAULT_SAMPLING)
    parser.add_argument("--out", default="outputs/table2.md", help="Markdown table")
    parser.add_argument("--json", default=None, help="all numbers as JSON (default: next to --out)")
    parser.add_argument("--plot", default=None, help="Fig. 3 PNG (learning curves)")


def _score_run(path: Path, benchmarks, ks: tuple[int, ...], args: argparse.Namespace) -> tuple[dict, dict]:
    """One run's row of the table (its last checkpoint on both benchmarks, at each K) and the
    evaluation options of its env."""
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import load_checkpoint, load_policy

    actor, _, cfg = load_policy(path)
    data = load_checkpoint(path / "checkpoints" / "last.pt")
    common = dict(
        layout=cfg.env.layout, obs_size=int(cfg.env.obs_size), env_kwargs=env_stroke_kwargs(cfg.env)
    )
    t0 = time.perf_counter()
    scores = evaluate_benchmarks(actor, benchmarks, **common)
    by_k = {"1": scores}
    for k in [k for k in ks if k > 1]:
        policy = learned_search(
            actor, k, cfg, seed=args.seed, temperature=args.temperature, sampling=args.sampling
        )
        by_k[str(k)] = evaluate_benchmarks(policy, benchmarks, **common)
    row = {
        "run": path,
        "scheme": scheme_of(cfg),
        "seed": int(cfg.seed),
        "frames": int(data["frames"]),
        "minutes": float(data.get("elapsed", 0.0)) / 60.0,
        "scores": scores,
        "by_k": by_k,
    }
    log.info(
        "%s (%s, seed %d): B1 %.2f, B2 %.2f%s (%.0f s)",
        path,
        row["scheme"],
        cfg.seed,
        scores["benchmark1/score"],
        scores["benchmark2/score"],
        "".join(
            f"; K={k}: {v['benchmark1/score']:.2f} / {v['benchmark2/score']:.2f}"
            for k, v in by_k.items()
            if k != "1"
        ),
        time.perf_counter() - t0,
    )
    return row, common


def run(args: argparse.Namespace) -> int:
    from paint_rl.envs.greedy import GreedyPolicy
    from paint_rl.render.files import check_writable, write_text_atomic

    ks = tuple(parse_proposals(args.proposals))
    # the report's files, checked before the evaluation of every run (which may take an hour)
    out = check_writable(args.out)
    json_out = check_writable(args.json or out.with_suffix(".json"), "--json")
    if args.plot:
        check_writable(args.plot, "--plot")
    runs = find_runs(args.runs)
    source = ImageSource.from_spec(args.images) if args.images else None
    benchmarks = [make_benchmark(k, args.n, args.seed, source) for k in (1, 2)]
    rows, baselines, common = [], {}, None
    interrupted = False
    try:
        for path in runs:
            row, common = _score_run(path, benchmarks, ks, args)
            rows.append(row)
        baselines["random policy"] = evaluate_benchmarks(random_policy(args.seed), benchmarks, **common)
        if args.greedy_k > 0:
            baselines[f"greedy search (K={args.greedy_k})"] = evaluate_benchmarks(
                GreedyPolicy(k=args.greedy_k, seed=args.seed), benchmarks, **common
            )
    except KeyboardInterrupt:  # Ctrl-C: the table of the runs finished is still written
        if not rows:
            raise
        interrupted = True
        log.warning("interrupted after %d of %d runs: writing the table of those", len(rows), len(runs))
    table = table2_markdown(rows, baselines, args.n, ks)
    if interrupted:
        table += f"\nInterrupted (Ctrl-C) after {len(rows)} of {len(runs)} runs.\n"
    write_text_atomic(out, table)
    dump = {
        "n": args.n,
        "seed": args.seed,
        "proposals": list(ks),
        "temperature": args.temperature,
        "sampling": args.sampling,
        "interrupted": interrupted,
        "runs": [{**r, "run": str(r["run"])} for r in rows],
        "baselines": baselines,
        "paper": PAPER_TABLE2,
    }
    write_text_atomic(json_out, json.dumps(dump, indent=2))
    if args.plot:
        plot_fig3(rows, Path(args.plot))
    print(table)
    return 130 if interrupted else 0
