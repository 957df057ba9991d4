"""Before/after gallery of the runtime painter's defaults (docs/painting.md, "Gallery").

For each of scikit-image's bundled photos (resized to 400 px on the long side) one row: the
target, the bundled policy (the default of ``paint-rl paint`` before issue 13), the greedy search
in 41 x 41 windows (the former ``--agent greedy``), and the whole-image greedy search (the new
default), all with the same stroke budget from a white canvas. Writes
``docs/img/painting/gallery.png`` and ``gallery.json`` (the metrics of every painting).

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/painting_gallery.py --strokes 2000
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import skimage.data
import torch
from PIL import Image

from paint_rl.painter.agents import make_agent
from paint_rl.painter.painter import Painter, PainterConfig
from paint_rl.render.images import grid_sheet

IMAGES = ("chelsea", "astronaut", "coffee")
COLUMNS = (
    "target",
    "bundled policy (old default)",
    "greedy in windows (old greedy)",
    "greedy search (new default)",
)


def _target(name: str, side: int = 400) -> torch.Tensor:
    image = Image.fromarray(getattr(skimage.data, name)())
    scale = side / max(image.size)
    image = image.resize((round(image.width * scale), round(image.height * scale)), Image.Resampling.LANCZOS)
    return torch.from_numpy(np.asarray(image.convert("RGB")).copy()).permute(2, 0, 1).float() / 255


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strokes", type=int, default=2000)
    parser.add_argument("--tile", type=int, default=240)
    parser.add_argument("--out", default="docs/img/painting")
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = make_agent("policy", policy_color="optimal")
    options = {k: policy.options[k] for k in ("width_range", "max_move", "alpha") if k in policy.options}
    report, rows = {}, []
    for name in IMAGES:
        target = _target(name)
        paintings = [target]
        report[name] = {}
        for label, agent, config in (
            ("policy", policy, PainterConfig(**options)),
            ("greedy-window", make_agent("greedy-window"), PainterConfig()),
            ("greedy", make_agent("greedy"), PainterConfig(polish=0)),  # the search alone, as documented
        ):
            result = Painter(agent, config).paint(target, args.strokes)
            m = result.metrics()
            report[name][label] = {
                k: m[k] for k in ("cumulative_reward", "l2_255", "psnr", "ssim", "strokes", "seconds")
            }
            print(name, label, report[name][label], flush=True)
            paintings.append(result.image)
        rows.append(paintings)
    grid = grid_sheet(rows, COLUMNS, args.tile)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    grid.quantize(256, method=Image.Quantize.MEDIANCUT).save(out / "gallery.png", optimize=True)
    (out / "gallery.json").write_text(
        json.dumps({"strokes": args.strokes, "images": report}, indent=2) + "\n"
    )


if __name__ == "__main__":
    main()
