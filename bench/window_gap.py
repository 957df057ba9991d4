"""Why the windowed greedy painter lost to the whole-image search: one change at a time.

Paints each image's centre crop (as ``bench/greedy_budgets.py``) with ``--strokes`` strokes by a
ladder of painters, from the windowed greedy search as it was the default (``GreedyAgent``,
64 candidates of which half keep a random colour, scale budgets by ``s ** -2``, 10 strokes per
window, each stroke starting where the last ended) to the whole-image search
(``StrokeSearch``), and prints the mean cumulative reward, MSE and PSNR of the 8-bit paintings.

    OMP_NUM_THREADS=1 PYTHONPATH=. python bench/window_gap.py --images DIR --max-images 4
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


def ladder():
    """``(label, paint(target, strokes) -> image)``, one change per row."""
    from paint_rl.painter.agents import GreedyAgent
    from paint_rl.painter.painter import Painter, PainterConfig
    from paint_rl.painter.stroke_search import SearchConfig, StrokeSearch

    def window(cf=0.5, **cfg):
        return lambda t, n: (
            Painter(GreedyAgent(k=64, color_fraction=cf), PainterConfig(**cfg)).paint(t, n).image
        )

    def search(**cfg):
        return lambda t, n: (
            Painter(StrokeSearch(SearchConfig(**cfg)), PainterConfig(polish=0)).paint(t, n).image
        )

    return [
        ("windows: as the default was (k 64, half random colours)", window()),
        ("windows: all candidates in least-squares colour", window(cf=1.0)),
        ("windows: + budget ~ s^-1, 5 strokes per window", window(cf=1.0, scale_power=1.0, window_steps=5)),
        (
            "windows: + brush starts at an error-drawn pixel",
            window(cf=1.0, scale_power=1.0, window_steps=5, start="error"),
        ),
        ("whole image, one stroke at a time (bench baseline)", lambda t, n: whole_image_greedy(t, n)[0]),
        (
            "whole-image search, k 64, no refinement, length 2",
            search(k=64, refine=0, rounds=0, length=2.0, eval_width=6.0),
        ),
        ("whole-image search, default (refinement, length 4)", search()),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", required=True)
    parser.add_argument("--max-images", type=int, default=4)
    parser.add_argument("--strokes", type=int, default=1000)
    parser.add_argument("--size", type=int, default=400)
    parser.add_argument("--out", default="outputs/bench/window_gap.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    files = sorted(p for p in Path(args.images).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    files = files[: args.max_images]
    targets = [load_crop(p, args.size) for p in files]
    rows = []
    for label, paint in ladder():
        ms, start = [], time.process_time()
        for target in targets:
            torch.manual_seed(0)
            ms.append(png_metrics(paint(target, args.strokes), target))
        row = {"painter": label, "cpu_s": time.process_time() - start}
        row.update({k: statistics.fmean(m[k] for m in ms) for k in ("cumulative_reward", "l2_255", "psnr")})
        row["per_image"] = [m["cumulative_reward"] for m in ms]
        rows.append(row)
        print(
            f"{label:58} {row['cumulative_reward']:6.2f} % MSE {row['l2_255']:6.0f} PSNR {row['psnr']:5.2f}"
            f"  ({row['cpu_s']:.0f} cpu s)",
            flush=True,
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps({"images": [p.stem for p in files], "strokes": args.strokes, "rows": rows}, indent=2)
        + "\n"
    )


if __name__ == "__main__":
    main()
