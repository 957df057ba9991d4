"""Paintings side by side, for docs/painting.md: the target, then each output folder's painting.

    PYTHONPATH=. python scripts/side_by_side.py TARGET OUT_DIR [OUT_DIR ...] --out docs/img/painting/x.jpg

``TARGET`` is the painted image; each ``OUT_DIR`` is a ``paint-rl paint --out`` folder
(``painting.png`` and ``metrics.json``). Every picture is scaled to ``--height`` pixels and
labelled below with the folder's agent, time, PSNR and cumulative reward.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from PIL import Image, ImageDraw


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("target")
    parser.add_argument("paintings", nargs="+", help="paint-rl paint output folders")
    parser.add_argument("--height", type=int, default=300)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    panels = [(Image.open(args.target).convert("RGB"), "target")]
    for folder in map(Path, args.paintings):
        m = json.loads((folder / "metrics.json").read_text())
        label = (
            f"{m['agent']}: {m['strokes']} strokes, {m['seconds']:.1f} s, "
            f"{m['psnr']:.2f} dB, {m['cumulative_reward']:.2f} %"
        )
        panels.append((Image.open(folder / "painting.png").convert("RGB"), label))
    scaled = [(p.resize((round(p.width * args.height / p.height), args.height)), t) for p, t in panels]
    band = 22
    sheet = Image.new("RGB", (sum(p.width for p, _ in scaled), args.height + band), "white")
    draw = ImageDraw.Draw(sheet)
    x = 0
    for picture, label in scaled:
        sheet.paste(picture, (x, 0))
        draw.text((x + 4, args.height + 5), label, fill="black")
        x += picture.width
    sheet.save(args.out, quality=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
