"""``paint-rl table3``: the paper's Table 3, runtime painting of 400 x 400 patches (see :mod:`paint_rl.eval.table3`)."""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import torch

from paint_rl.cli.options import add_learned_search, add_polish, add_start, count
from paint_rl.cli.paint import parse_scales
from paint_rl.envs.data import BUILTIN_HELDOUT, ImageSource
from paint_rl.eval.table3 import (
    LABELS,
    PAPER_TABLE3,
    _grid,
    by_image,
    by_image_markdown,
    cut_patches,
    summarise,
    table3_markdown,
)
from paint_rl.painter.agents import AGENTS, COLOR_MODES, DEFAULT_SAMPLING, DEFAULT_STOP, make_agent
from paint_rl.painter.metrics import image_metrics
from paint_rl.painter.painter import Painter, PainterConfig
from paint_rl.render.files import check_writable, write_text_atomic
from paint_rl.render.media import make_medium

log = logging.getLogger(__name__)


def _agents(text: str) -> list[str]:
    names = [a.strip() for a in text.split(",") if a.strip()]
    bad = [a for a in names if a not in AGENTS]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"--agents takes a comma-separated list of {AGENTS}, got {text!r}")
    return list(dict.fromkeys(names))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--images",
        default=None,
        help=f"folder (or image file) to cut the patches from (default: the held-out built-ins {BUILTIN_HELDOUT})",
    )
    parser.add_argument(
        "--max-images",
        type=count(1),
        default=10,
        help="use the first M images by name (default 10, as in the paper)",
    )
    parser.add_argument("--n", type=count(1), default=1000, help="patches (default 1000)")
    parser.add_argument("--size", type=count(1), default=400, help="patch side in pixels (default 400)")
    parser.add_argument(
        "--strokes", type=count(0), default=1000, help="stroke budget per patch (default 1000)"
    )
    parser.add_argument(
        "--agents",
        type=_agents,
        default=["policy", "greedy", "random"],
        help="painters, e.g. policy,greedy,random",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="policy checkpoint (default: the bundled policy), or a shipped policy's name: bundled, deterministic",
    )
    parser.add_argument(
        "--policy-color",
        choices=COLOR_MODES,
        default="optimal",
        help="the policy's strokes in their least-squares colour (default, as paint-rl paint) or its own",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the patches, the window sampler and the agents"
    )
    parser.add_argument(
        "--small",
        choices=("upscale", "skip"),
        default="upscale",
        help="images smaller than the patch: upscale (short side to --size) or skip",
    )
    parser.add_argument(
        "--scales",
        type=parse_scales,
        default=None,
        help="painter window scales, coarse to fine (default: the painter's)",
    )
    parser.add_argument(
        "--scale-power",
        type=float,
        default=PainterConfig.scale_power,
        help=f"painter: stroke budget of scale s ~ s^-power (default {PainterConfig.scale_power:g})",
    )
    parser.add_argument(
        "--no-coarse-floor",
        action="store_true",
        help="painter: split the budget by --scale-power alone (by default the coarsest scale gets "
        "at least the strokes to visit the canvas once, and budgets too low for that start at a "
        "coarser scale, as in paint-rl paint)",
    )
    parser.add_argument(
        "--k", type=count(1), default=None, help="greedy: candidate strokes per step (default: the agent's)"
    )
    add_polish(parser)
    add_start(parser)
    add_learned_search(parser)
    parser.add_argument("--threads", type=count(0), default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--out", default="outputs/table3.md", help="Markdown table")
    parser.add_argument("--json", default=None, help="all numbers as JSON (default: next to --out)")
    parser.add_argument("--pictures", default=None, help="folder for grid.png (target | each agent)")
    parser.add_argument(
        "--grid-rows", type=count(0), default=4, help="patches shown in grid.png (the first of each image)"
    )
    parser.add_argument(
        "--tile", type=count(1), default=200, help="side in pixels of one picture in grid.png"
    )
    parser.add_argument(
        "--colors",
        type=count(0),
        default=256,
        help="grid.png palette size, to keep the file small (0: full colour)",
    )
    parser.add_argument("--no-progress", action="store_true", help="log a line per patch instead of a bar")


def run(args: argparse.Namespace) -> int:
    if args.strokes < 0:
        raise ValueError(f"--strokes must be >= 0, got {args.strokes}")
    if args.max_images < 1:
        raise ValueError(f"--max-images must be >= 1, got {args.max_images}")
    if not 0 <= args.scale_power < float("inf"):  # NaN fails too
        raise ValueError(f"--scale-power must be finite and >= 0, got {args.scale_power}")
    # the report's files, checked before the painting (which may take an hour)
    out = check_writable(args.out)
    json_out = check_writable(args.json or out.with_suffix(".json"), "--json")
    if args.pictures:
        check_writable(args.pictures, "--pictures", folder=True)
    if args.threads:
        torch.set_num_threads(args.threads)
    source = ImageSource.from_spec(args.images) if args.images else ImageSource.builtin(BUILTIN_HELDOUT)
    source = source.subset(range(min(args.max_images, len(source))))
    agents = {
        name: make_agent(
            name,
            checkpoint=args.checkpoint,
            seed=args.seed,
            k=args.k,
            policy_color=args.policy_color,
            proposals=getattr(args, "proposals", 1),
            temperature=getattr(args, "temperature", 1.0),
            sampling=getattr(args, "sampling", DEFAULT_SAMPLING),
            retries=getattr(args, "retries", 0),
            stop=getattr(args, "stop", DEFAULT_STOP),
            stop_ratio=getattr(args, "stop_ratio", None),
        )
        for name in args.agents
    }
    # one painter config and medium for every agent: the policy's training options when it paints
    options = getattr(agents.get("policy"), "options", {})
    config = PainterConfig.for_policy(
        options,
        scales=args.scales,
        scale_power=args.scale_power,
        coarse_floor=not args.no_coarse_floor,
        polish=args.polish,
        start=args.start,
    )
    brush = options.get("brush", "round")
    if "greedy" in agents and brush != "round":
        agents["greedy"] = make_agent("greedy", seed=args.seed, k=args.k, brush=brush, alpha=config.alpha)

    rows: dict[str, list[dict]] = {name: [] for name in agents}
    grid: list[list[torch.Tensor]] = []
    grid_names: list[str] = []
    patches = cut_patches(source, args.n, args.size, args.seed, args.small)
    bar = None
    if not args.no_progress:
        from paint_rl.render.progress import progress_bar

        bar = progress_bar(args.n, "patch", "table3")
    start = time.perf_counter()
    interrupted = False
    try:
        for index, name, target in patches:
            # the grid shows the first patch of each of the first images (more variety than patches 0, 1, ...)
            shown = [target] if len(grid) < args.grid_rows and name not in grid_names else None
            for agent_name, agent in agents.items():
                painter = Painter(agent, config, seed=args.seed + index)
                medium = make_medium(brush, args.size, args.size)
                result = painter.paint(target, args.strokes, medium=medium)
                m = image_metrics(result.image, result.target, initial_loss=result.initial_loss)
                rows[agent_name].append(
                    {
                        "patch": index,
                        "image": name,
                        **m,
                        "strokes": len(result.strokes),
                        "seconds": result.seconds,
                        "polish": painter.polished,
                    }
                )
                if shown is not None:
                    shown.append(result.image)
            if shown is not None:
                grid.append(shown)
                grid_names.append(name)
            line = ", ".join(f"{a} {rows[a][-1]['cumulative_reward']:.2f}%" for a in agents)
            if bar is not None:
                bar.set_postfix_str(line)
                bar.update(1)
            else:
                log.info("patch %d/%d (%s): cumulative reward %s", index + 1, args.n, name, line)
    except KeyboardInterrupt:  # Ctrl-C: the table of the patches every agent finished is still written
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
    done = min(len(r) for r in rows.values())
    if interrupted:
        rows = {a: r[:done] for a, r in rows.items()}
        log.warning("interrupted after %d of %d patches: writing the table of those", done, args.n)
        if done == 0:
            return 130
    summary = {a: summarise(r) for a, r in rows.items()}
    per_image = by_image(rows)
    polished = {
        a: (min((row["polish"] for row in r), default=0), max((row["polish"] for row in r), default=0))
        for a, r in rows.items()
    }
    table = table3_markdown(
        summary, n=done, size=args.size, strokes=args.strokes, images=len(source), polish=polished
    )
    table += "\nMean cumulative reward (%) by image:\n\n" + by_image_markdown(per_image)
    write_text_atomic(out, table)
    dump = {
        "n": done,
        "interrupted": interrupted,  # Ctrl-C: the patches every agent finished
        "size": args.size,
        "strokes": args.strokes,
        "seed": args.seed,
        "images": list(source.names),
        "grid": grid_names,
        "checkpoint": None if "policy" not in agents else str(args.checkpoint or "bundled"),
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in vars(config).items()},
        "brush": brush,
        "seconds": time.perf_counter() - start,
        "summary": summary,
        "by_image": per_image,
        "patches": rows,
        "paper": PAPER_TABLE3,
    }
    write_text_atomic(json_out, json.dumps(dump, indent=2) + "\n")
    if args.pictures and grid:
        path = _grid(
            grid,
            ["target", *(LABELS.get(a, a) for a in agents)],
            args.tile,
            Path(args.pictures) / "grid.png",
            args.colors,
        )
        log.info("wrote %s", path)
    print(table)
    return 130 if interrupted else 0
