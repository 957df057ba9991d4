"""Sweep the whole-image greedy search's options at one budget, on crops of your own images.

Each setting is a JSON object of :class:`paint_rl.painter.stroke_search.SearchConfig` fields
(``{}`` is the default). Every setting paints the same crops: for each image (sorted by name, the
first ``--max-images``), one seeded ``--size`` x ``--size`` crop after resizing the image so that
its short side is ``--short`` pixels. Prints mean and worst cumulative reward (%) and the wall
time per setting; writes JSON. Tune on images outside any test set.

    PYTHONPATH=. python bench/search_sweep.py --images DIR --strokes 1000 '{}' '{"k": 64, "refine": 32}'
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch


def crops(folder: Path, n: int, size: int, short: int, seed: int) -> list[torch.Tensor]:
    from PIL import Image

    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))[:n]
    if not files:
        raise SystemExit(f"{folder}: no .jpg or .png images")
    rng = np.random.default_rng(seed)
    out = []
    for f in files:
        image = Image.open(f).convert("RGB")
        scale = short / min(image.size)
        image = image.resize(
            (round(image.size[0] * scale), round(image.size[1] * scale)), Image.Resampling.LANCZOS
        )
        a = np.asarray(image)
        if min(a.shape[:2]) < size:
            raise SystemExit(f"{f}: smaller than {size} px after resizing; raise --short")
        y = int(rng.integers(0, a.shape[0] - size + 1))
        x = int(rng.integers(0, a.shape[1] - size + 1))
        out.append(torch.from_numpy(a[y : y + size, x : x + size].copy()).permute(2, 0, 1).float() / 255)
    return out


def main() -> None:
    from paint_rl.painter.painter import Painter, PainterConfig
    from paint_rl.painter.stroke_search import SearchConfig, StrokeSearch

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("settings", nargs="*", default=["{}"], help="SearchConfig fields as JSON objects")
    parser.add_argument("--images", required=True, help="folder of images to crop")
    parser.add_argument("--max-images", type=int, default=8)
    parser.add_argument("--size", type=int, default=400)
    parser.add_argument("--short", type=int, default=560, help="resize so that the short side is this")
    parser.add_argument("--strokes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", default="outputs/bench/search_sweep.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    patches = crops(Path(args.images), args.max_images, args.size, args.short, args.seed)
    rows = []
    print(f"{len(patches)} crops of {args.size} px, {args.strokes} strokes")
    print(f"{'setting':60} {'cum % mean':>10} {'worst':>7} {'wall s':>7}")
    for text in args.settings:
        setting = json.loads(text)
        start = time.perf_counter()
        cums = []
        for target in patches:
            result = Painter(StrokeSearch(SearchConfig(**setting)), PainterConfig(polish=0)).paint(
                target, args.strokes
            )
            cums.append(100 * (1 - result.loss / result.initial_loss))
        wall = time.perf_counter() - start
        rows.append(
            {"setting": setting, "cumulative_reward": cums, "mean": float(np.mean(cums)), "wall_s": wall}
        )
        print(f"{text:60} {np.mean(cums):>10.2f} {np.min(cums):>7.2f} {wall:>7.1f}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
