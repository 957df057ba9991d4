"""Pictures of the default painter (the whole-image greedy search) for docs/painting.md (docs/img/painting/).

    PYTHONPATH=. python scripts/painting_figures.py [--strokes 4000] [--out docs/img/painting]

Each figure is the reference beside the painting (palette PNG, small enough to commit); the first
image also gets a time-lapse GIF. Prints each image's metrics and writes them to metrics.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from paint_rl.envs.data import ImageSource
from paint_rl.painter.painter import Painter
from paint_rl.painter.stroke_search import StrokeSearch
from paint_rl.render.strokes import write_timelapse

IMAGES = ("chelsea", "astronaut", "coffee")


def _small(image: torch.Tensor, width: int) -> Image.Image:
    array = image.clamp(0, 1).mul(255).round().byte().permute(1, 2, 0).numpy()
    img = Image.fromarray(array)
    return img.resize((width, round(img.height * width / img.width)), Image.Resampling.LANCZOS)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--strokes", type=int, default=4000)
    parser.add_argument("--side", type=int, default=400, help="long side of the painted image")
    parser.add_argument("--out", default="docs/img/painting")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    source = ImageSource.builtin(IMAGES)
    report = {}
    for i, name in enumerate(IMAGES):
        array = source.load(i)
        h, w = array.shape[:2]
        scale = args.side / max(h, w)
        small = Image.fromarray(array).resize((round(w * scale), round(h * scale)), Image.Resampling.LANCZOS)
        target = torch.from_numpy(np.asarray(small).copy()).permute(2, 0, 1).float() / 255
        result = Painter(StrokeSearch(seed=0), seed=0).paint(target, args.strokes)
        metrics = result.metrics()
        report[name] = {
            k: metrics[k] for k in ("l2_255", "psnr", "ssim", "cumulative_reward", "strokes", "seconds")
        }
        report[name]["size"] = [target.shape[2], target.shape[1]]
        print(name, report[name], flush=True)
        left, right = _small(result.target, 240), _small(result.image, 240)
        fig = Image.new("RGB", (left.width * 2 + 4, left.height), "white")
        fig.paste(left, (0, 0))
        fig.paste(right, (left.width + 4, 0))
        fig.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(out / f"{name}.png", optimize=True)
        if i == 0:
            write_timelapse(
                result.strokes,
                out / f"{name}_timelapse.gif",
                frames=24,
                max_side=160,
                colors=64,
                final_hold=6,
            )
    (out / "metrics.json").write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
