"""Greedy painters against the whole-image greedy baseline, at several stroke budgets.

Each image's centre ``--size`` crop (upscaled first when its short side is smaller, as
``paint-rl table3`` does) is painted from a white canvas by each painter at each budget:

* ``baseline``: ``bench/whole_image_greedy.py`` (one stroke at a time over the whole image, 64
  least-squares-coloured capsules around an error-drawn position, sizes H/8 to H/80 over the run);
* ``greedy``: the default agent, ``paint_rl.painter.stroke_search.StrokeSearch`` with its defaults;
* ``greedy-window``: the greedy search inside 41 x 41 windows (``GreedyAgent`` in the windowed
  ``Painter`` with its defaults: what ``paint-rl paint --agent greedy`` was before).

Metrics are those of the painting as an 8-bit PNG (cumulative reward from the white canvas,
MSE on 0-255, PSNR); seconds are CPU seconds of the process (the machines here are shared).
Prints a table of means over images and writes JSON (``--out``).

    OMP_NUM_THREADS=1 PYTHONPATH=. python bench/greedy_budgets.py --images DIR --budgets 500,1000,5000
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from whole_image_greedy import load_crop, png_metrics, whole_image_greedy  # noqa: E402

PAINTERS = ("baseline", "greedy", "greedy-window")


def paint(
    name: str, target: torch.Tensor, strokes: int, seed: int = 0, search: dict | None = None
) -> torch.Tensor:
    """The painting of ``target`` by painter ``name`` with ``strokes`` strokes (``search``:
    ``SearchConfig`` fields for ``greedy``)."""
    if name == "baseline":
        return whole_image_greedy(target, strokes, seed=seed)[0]
    from paint_rl.painter.agents import make_agent
    from paint_rl.painter.painter import Painter, PainterConfig
    from paint_rl.painter.stroke_search import SearchConfig, StrokeSearch

    agent = (
        StrokeSearch(SearchConfig(**search), seed=seed)
        if name == "greedy" and search
        else make_agent(name, seed=seed)
    )
    return Painter(agent, PainterConfig(polish=0), seed=seed).paint(target, strokes).image  # the search alone


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--images", required=True, help="folder of images (or a comma-separated list of files)"
    )
    parser.add_argument("--size", type=int, default=400)
    parser.add_argument("--budgets", default="500,1000,2000,5000,10000,20000")
    parser.add_argument("--painters", default=",".join(PAINTERS))
    parser.add_argument("--max-images", type=int, default=0, help="use the first M images by name (0: all)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--search", default=None, help="greedy: SearchConfig fields as JSON, e.g. '{\"k\": 8}'"
    )
    parser.add_argument("--out", default="outputs/bench/greedy_budgets.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if "," in args.images or Path(args.images).is_file():
        files = [Path(p) for p in args.images.split(",")]
    else:
        files = sorted(
            p for p in Path(args.images).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png")
        )
    if args.max_images:
        files = files[: args.max_images]
    budgets = [int(b) for b in args.budgets.split(",")]
    painters = [p for p in args.painters.split(",") if p]
    rows = []
    for path in files:
        target = load_crop(path, args.size)
        for strokes in budgets:
            for name in painters:
                start = time.process_time()
                image = paint(
                    name, target, strokes, args.seed, json.loads(args.search) if args.search else None
                )
                seconds = time.process_time() - start
                row = {"image": path.stem, "strokes": strokes, "painter": name, "cpu_s": seconds}
                row.update(png_metrics(image, target))
                rows.append(row)
                print(json.dumps(row), flush=True)
    print(f"\n{len(files)} images, centre {args.size} x {args.size} crops; means over images")
    print(f"{'strokes':>7} {'painter':14} {'cum %':>6} {'MSE255':>7} {'PSNR':>6} {'cpu s':>6}")
    summary = []
    for strokes in budgets:
        for name in painters:
            sel = [r for r in rows if r["strokes"] == strokes and r["painter"] == name]
            mean = {
                k: statistics.fmean(r[k] for r in sel)
                for k in ("cumulative_reward", "l2_255", "psnr", "cpu_s")
            }
            summary.append({"strokes": strokes, "painter": name, "images": len(sel), **mean})
            print(
                f"{strokes:>7} {name:14} {mean['cumulative_reward']:>6.2f} {mean['l2_255']:>7.0f} "
                f"{mean['psnr']:>6.2f} {mean['cpu_s']:>6.1f}"
            )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "size": args.size,
        "images": [p.stem for p in files],
        "search": args.search,
        "summary": summary,
        "rows": rows,
    }
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
