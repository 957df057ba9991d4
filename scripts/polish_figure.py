"""The polish, as a picture for docs/painting.md: a photo painted with 1000 strokes by the greedy
search alone, and the same strokes after the joint refinement (``paint_rl.painter.polish``).

    PYTHONPATH=. python scripts/polish_figure.py [--strokes 1000] [--steps 60] [--out docs/img/painting]

Writes ``polish.png`` (target | greedy search | + polish, with a 3x close-up row below) and
``polish.json`` (both paintings' metrics and times).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from paint_rl.envs.data import ImageSource
from paint_rl.painter.metrics import image_metrics
from paint_rl.painter.painter import Painter, PainterConfig
from paint_rl.painter.polish import polish
from paint_rl.painter.stroke_search import StrokeSearch


def _picture(image: torch.Tensor) -> Image.Image:
    return Image.fromarray(image.clamp(0, 1).mul(255).round().byte().permute(1, 2, 0).numpy())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--image", default="astronaut", help="a scikit-image photo name")
    parser.add_argument("--strokes", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--out", default="docs/img/painting")
    args = parser.parse_args()
    torch.set_num_threads(1)
    source = ImageSource.builtin((args.image,))
    array = np.asarray(Image.fromarray(source.load(0)).resize((400, 400), Image.Resampling.LANCZOS))
    target = torch.from_numpy(array.copy()).permute(2, 0, 1).float() / 255
    t = time.perf_counter()
    painted = Painter(StrokeSearch(seed=0), PainterConfig(polish=0)).paint(target, args.strokes)
    greedy_s = time.perf_counter() - t
    refined = polish(painted.strokes, target, steps=args.steps)
    rows = {
        "greedy search": (painted.image, greedy_s),
        f"+ polish ({args.steps} steps)": (refined.image, greedy_s + refined.seconds),
    }
    metrics = {}
    for name, (image, seconds) in rows.items():
        m = image_metrics(image, target, initial_loss=painted.initial_loss)
        metrics[name] = {k: round(float(v), 4) for k, v in m.items()} | {"seconds": round(seconds, 2)}
        print(f"{name}: {m['cumulative_reward']:.2f} %, PSNR {m['psnr']:.2f} dB, {seconds:.1f} s")
    pictures = [_picture(target), *(_picture(image) for image, _ in rows.values())]
    crop = (140, 60, 273, 193)  # a 133 px square (the face), shown 3x below
    sheet = Image.new("RGB", (3 * 400, 800), "white")
    for i, picture in enumerate(pictures):
        sheet.paste(picture, (400 * i, 0))
        sheet.paste(picture.crop(crop).resize((399, 399), Image.Resampling.NEAREST), (400 * i, 400))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sheet.quantize(256).save(out / "polish.png", optimize=True)
    summary = {"image": args.image, "size": [400, 400], "strokes": args.strokes, "steps": args.steps}
    (out / "polish.json").write_text(json.dumps(summary | {"metrics": metrics}, indent=2) + "\n")
    print(f"wrote {out / 'polish.png'}")


if __name__ == "__main__":
    main()
