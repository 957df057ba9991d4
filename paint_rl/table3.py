"""``paint-rl table3``: the paper's Table 3, runtime painting of 400 x 400 patches.

``N`` seeded square crops (default 1000 of 400 x 400) are cut from the reference images, spread
evenly over them, and painted from a blank canvas by each agent (default: the bundled policy, the
greedy search painter and a random policy) with the same stroke budget (default 1000), the same
:class:`~paint_rl.paint.PainterConfig`, the same medium and the same window-sampler seed. Per agent
the table gives mean ± standard deviation over patches of the L2 on 0-255 (per-pixel MSE), the
cumulative reward ``100 (L0 - LT) / L0``, PSNR, SSIM, and seconds per patch, with the paper's rows
beside.

Patches: image ``i`` gets an even share of ``N``; each patch is a crop at a uniformly drawn
position (``numpy.random.default_rng(seed)``). An image whose short side is under the patch size
is upscaled (bicubic, aspect kept) so that its short side equals the patch size, with a logged
note; ``--small skip`` drops such images instead. Images are loaded one at a time, so memory holds
one image and its painted patches, never the whole set.

The paper's L2 scale is not stated (DESIGN section 5: 1485 cannot be a per-pixel MSE on 0-255
together with 98% cumulative reward), so compare with the paper through the cumulative reward.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from paint_rl.agents import AGENTS, COLOR_MODES, make_agent
from paint_rl.data import BUILTIN_HELDOUT, ImageSource
from paint_rl.media import make_medium
from paint_rl.metrics import image_metrics
from paint_rl.paint import Painter, PainterConfig
from paint_rl.paint_cli import parse_scales

log = logging.getLogger(__name__)

__all__ = ["PAPER_TABLE3", "add_arguments", "by_image", "cut_patches", "run", "summarise", "table3_markdown"]

#: The paper's Table 3: 1000 patches of 400 x 400, 1000 strokes (L2 of unstated scale, cumulative reward %).
PAPER_TABLE3 = {
    "LPaintB": {"l2": 1485.0, "cumulative_reward": 98.25},
    "PaintBot": {"l2": 1920.0, "cumulative_reward": 97.74},
}
METRICS = ("l2_255", "cumulative_reward", "psnr", "ssim", "seconds")
LABELS = {
    "policy": "policy (this repo)",
    "greedy": "greedy search",
    "random": "random policy",
    "greedy-window": "greedy search in windows",
}


def _fit(image: np.ndarray, size: int, name: str, small: str) -> np.ndarray | None:
    """``image`` as is, upscaled so that its short side is ``size``, or ``None`` (skipped)."""
    h, w, _ = image.shape
    if min(h, w) >= size:
        return image
    if small == "skip":
        log.warning("%s: %d x %d is smaller than the %d px patch; skipped", name, w, h, size)
        return None
    from PIL import Image

    scale = size / min(h, w)
    new = (max(size, math.ceil(w * scale)), max(size, math.ceil(h * scale)))
    log.info("%s: %d x %d is smaller than the %d px patch; upscaled to %d x %d", name, w, h, size, *new)
    return np.asarray(Image.fromarray(image).resize(new, Image.Resampling.BICUBIC))


def cut_patches(source: ImageSource, n: int, size: int, seed: int, small: str = "upscale"):
    """Yield ``(index, image name, patch)``: ``n`` seeded ``size`` x ``size`` crops, ``(3, S, S)``
    float in [0, 1], spread evenly over the images (one image in memory at a time).

    Raises:
        ValueError: ``n`` or ``size`` below 1, an empty source, or (with ``small="skip"``) no
            image as large as the patch.
    """
    if n < 1 or size < 1:
        raise ValueError(f"--n and --size must be >= 1, got n={n}, size={size}")
    if len(source) == 0:
        raise ValueError("the image source is empty")
    rng = np.random.default_rng(seed)
    done = 0
    for i in range(len(source)):
        want = -(-(n - done) // (len(source) - i))  # an even share of what is still missing
        if want <= 0:
            break
        image = _fit(source.load(i), size, source.names[i], small)
        if image is None:
            continue
        h, w, _ = image.shape
        for _ in range(want):
            r, c = int(rng.integers(0, h - size + 1)), int(rng.integers(0, w - size + 1))
            crop = image[r : r + size, c : c + size]
            yield (
                done,
                Path(source.names[i]).stem,
                torch.from_numpy(crop.copy()).permute(2, 0, 1).float() / 255.0,
            )
            done += 1
    if done == 0:
        raise ValueError(
            f"no image is at least {size} x {size} ({', '.join(source.names)}); use --small upscale"
        )
    if done < n:
        log.warning("only %d of %d patches: the images after the skipped ones took no extra share", done, n)


def summarise(rows: list[dict]) -> dict[str, dict[str, float]]:
    """Mean and sample standard deviation of each metric over patches."""
    out = {}
    for key in METRICS:
        values = [r[key] for r in rows if math.isfinite(r[key])]
        mean = statistics.fmean(values) if values else float("nan")
        std = statistics.stdev(values) if len(values) > 1 else float("nan")
        out[key] = {"mean": mean, "std": std}
    return out


def by_image(rows: dict[str, list[dict]]) -> dict[str, dict[str, float]]:
    """Mean cumulative reward per image and agent: ``{image: {agent: mean}}`` in patch order."""
    out: dict[str, dict[str, float]] = {}
    for agent, agent_rows in rows.items():
        groups: dict[str, list[float]] = {}
        for r in agent_rows:
            groups.setdefault(r["image"], []).append(r["cumulative_reward"])
        for image, values in groups.items():
            out.setdefault(image, {})[agent] = statistics.fmean(values)
    return out


def by_image_markdown(table: dict[str, dict[str, float]]) -> str:
    """Mean cumulative reward (%) per image: one row per image, one column per agent."""
    agents = list(next(iter(table.values()))) if table else []
    lines = [
        "| image | " + " | ".join(LABELS.get(a, a) for a in agents) + " |",
        "| --- |" + " ---: |" * len(agents),
    ]
    for image, means in table.items():
        lines.append(f"| {image} | " + " | ".join(f"{means[a]:.2f}" for a in agents) + " |")
    return "\n".join(lines) + "\n"


def _cell(stat: dict, digits: int) -> str:
    if math.isnan(stat["std"]):
        return f"{stat['mean']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def table3_markdown(summary: dict[str, dict], *, n: int, size: int, strokes: int, images: int) -> str:
    """The Markdown table: one row per agent (mean ± std over patches), the paper's rows below."""
    lines = [
        "| painter | L2 (MSE, 0-255) | cumulative reward (%) | PSNR (dB) | SSIM | s / patch |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, stats in summary.items():
        lines.append(
            f"| {LABELS.get(name, name)} | {_cell(stats['l2_255'], 1)} | {_cell(stats['cumulative_reward'], 2)} | "
            f"{_cell(stats['psnr'], 2)} | {_cell(stats['ssim'], 3)} | {_cell(stats['seconds'], 2)} |"
        )
    for name, paper in PAPER_TABLE3.items():
        lines.append(
            f"| paper: {name} | {paper['l2']:.0f} (scale not stated) | {paper['cumulative_reward']:.2f} | - | - | - |"
        )
    lines.append("")
    lines.append(
        f"{n} patches of {size} x {size} from {images} reference images, {strokes} strokes each from a "
        "blank canvas, mean ± sample standard deviation over patches. The paper's L2 scale is not "
        "stated (it cannot be a per-pixel MSE on 0-255 at 98% cumulative reward): compare through "
        "the cumulative reward."
    )
    return "\n".join(lines) + "\n"


def _grid(rows: list[list[torch.Tensor]], labels: list[str], tile: int, path: Path, colors: int = 0) -> Path:
    """A PNG: one row per patch, one column per image (target, then each agent's painting)."""
    from PIL import Image, ImageDraw

    head, pad = 18, 4
    cols = len(labels)
    grid = Image.new("RGB", (cols * (tile + pad) + pad, head + len(rows) * (tile + pad) + pad), "white")
    draw = ImageDraw.Draw(grid)
    for j, label in enumerate(labels):
        draw.text((pad + j * (tile + pad) + 2, 3), label, fill="black")
    for i, images in enumerate(rows):
        for j, image in enumerate(images):
            array = image.clamp(0, 1).mul(255).round().byte().permute(1, 2, 0).numpy()
            cell = Image.fromarray(array, "RGB").resize((tile, tile), Image.Resampling.LANCZOS)
            grid.paste(cell, (pad + j * (tile + pad), head + pad + i * (tile + pad)))
    path.parent.mkdir(parents=True, exist_ok=True)
    if colors:  # a palette PNG is a few times smaller; the paintings have few colours anyway
        grid = grid.quantize(colors, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.FLOYDSTEINBERG)
    grid.save(path, optimize=True)
    return path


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
        type=int,
        default=10,
        help="use the first M images by name (default 10, as in the paper)",
    )
    parser.add_argument("--n", type=int, default=1000, help="patches (default 1000)")
    parser.add_argument("--size", type=int, default=400, help="patch side in pixels (default 400)")
    parser.add_argument("--strokes", type=int, default=1000, help="stroke budget per patch (default 1000)")
    parser.add_argument(
        "--agents",
        type=_agents,
        default=["policy", "greedy", "random"],
        help="painters, e.g. policy,greedy,random",
    )
    parser.add_argument("--checkpoint", default=None, help="policy checkpoint (default: the bundled policy)")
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
        default=2.0,
        help="painter: stroke budget of scale s ~ s^-power (default 2)",
    )
    parser.add_argument(
        "--k", type=int, default=None, help="greedy: candidate strokes per step (default: the agent's)"
    )
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--out", default="outputs/table3.md", help="Markdown table")
    parser.add_argument("--json", default=None, help="all numbers as JSON (default: next to --out)")
    parser.add_argument("--pictures", default=None, help="folder for grid.png (target | each agent)")
    parser.add_argument(
        "--grid-rows", type=int, default=4, help="patches shown in grid.png (the first of each image)"
    )
    parser.add_argument("--tile", type=int, default=200, help="side in pixels of one picture in grid.png")
    parser.add_argument(
        "--colors",
        type=int,
        default=256,
        help="grid.png palette size, to keep the file small (0: full colour)",
    )
    parser.add_argument("--no-progress", action="store_true", help="log a line per patch instead of a bar")


def run(args: argparse.Namespace) -> int:
    if args.strokes < 0:
        raise ValueError(f"--strokes must be >= 0, got {args.strokes}")
    if args.max_images < 1:
        raise ValueError(f"--max-images must be >= 1, got {args.max_images}")
    if args.threads:
        torch.set_num_threads(args.threads)
    source = ImageSource.from_spec(args.images) if args.images else ImageSource.builtin(BUILTIN_HELDOUT)
    source = source.subset(range(min(args.max_images, len(source))))
    agents = {
        name: make_agent(
            name, checkpoint=args.checkpoint, seed=args.seed, k=args.k, policy_color=args.policy_color
        )
        for name in args.agents
    }
    # one painter config and medium for every agent: the policy's training options when it paints
    options = getattr(agents.get("policy"), "options", {})
    config = PainterConfig(
        scales=args.scales,
        scale_power=args.scale_power,
        **{k: options[k] for k in ("width_range", "max_move", "alpha") if k in options},
    )
    if "canvas_size" in options:
        config.window = int(options["canvas_size"])
    brush = options.get("brush", "round")
    if "greedy" in agents and brush != "round":
        agents["greedy"] = make_agent("greedy", seed=args.seed, k=args.k, brush=brush, alpha=config.alpha)

    rows: dict[str, list[dict]] = {name: [] for name in agents}
    grid: list[list[torch.Tensor]] = []
    grid_names: list[str] = []
    patches = cut_patches(source, args.n, args.size, args.seed, args.small)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.n, unit="patch", desc="table3", dynamic_ncols=True)
    start = time.perf_counter()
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
    finally:
        if bar is not None:
            bar.close()
    done = len(next(iter(rows.values())))
    summary = {a: summarise(r) for a, r in rows.items()}
    per_image = by_image(rows)
    table = table3_markdown(summary, n=done, size=args.size, strokes=args.strokes, images=len(source))
    table += "\nMean cumulative reward (%) by image:\n\n" + by_image_markdown(per_image)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(table)
    dump = {
        "n": done,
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
    Path(args.json or out.with_suffix(".json")).write_text(json.dumps(dump, indent=2) + "\n")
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
    return 0
