"""Pictures for docs/media.md: a stroke sample per brush, and one image painted in each medium.

The painted images come from :func:`paint_rl.painter.closed_loop.greedy_paint` (closed loop: every step observes
the medium's own canvas) on scikit-image's ``chelsea`` (a held-out image), resized to ``--size``.
Timings are wall-clock on this machine with one torch thread; "medium s" is the time spent inside
the medium's ``draw`` and ``image`` calls, the rest is candidate scoring with the tensor proxy.

    PYTHONPATH=. python scripts/media_gallery.py [--strokes 400] [--size 160] [--out docs/img/media]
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
from paint_rl.painter.closed_loop import greedy_paint
from paint_rl.render.brushes import BRUSHES
from paint_rl.render.media import make_medium

MYPAINT_MEDIA = ("mypaint:deevad/brush", "mypaint:tanda/oil-03-paint", "mypaint:classic/charcoal")


class Timed:
    """Wraps a medium and adds up the time spent in it."""

    def __init__(self, medium):
        self.medium, self.seconds = medium, 0.0

    def __getattr__(self, name):
        return getattr(self.medium, name)

    def _timed(self, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        self.seconds += time.perf_counter() - t0
        return out

    def draw(self, *args):
        return self._timed(self.medium.draw, *args)

    def read(self, *args):
        return self._timed(self.medium.read, *args)

    def image(self):
        return self._timed(self.medium.image)


def save(image: torch.Tensor, path: Path, scale: int = 1) -> None:
    array = (image.clamp(0, 1).permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
    pil = Image.fromarray(array)
    if scale != 1:
        pil = pil.resize((pil.width * scale, pil.height * scale), Image.NEAREST)
    pil.save(path, optimize=True)


def sample_strokes():
    """A fixed set of strokes showing widths 4 to 40, crossings and a dab, on a 100 x 400 strip."""
    p0 = torch.tensor([[20.0, 20], [50, 30], [80, 20], [30, 200], [70, 210], [50, 330], [50, 380]])
    p1 = torch.tensor([[20.0, 180], [50, 170], [85, 180], [80, 290], [25, 300], [50, 330], [52, 382]])
    width = torch.tensor([8.0, 20, 4, 30, 14, 40, 6])
    color = torch.tensor(
        [
            [0.8, 0.1, 0.1],
            [0.1, 0.3, 0.8],
            [0.1, 0.6, 0.2],
            [0.9, 0.7, 0.1],
            [0.2, 0.2, 0.6],
            [0.6, 0.2, 0.6],
            [0, 0, 0],
        ]
    )
    return p0, p1, width, color


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--strokes", type=int, default=400)
    parser.add_argument("--size", type=int, default=160)
    parser.add_argument("--candidates", type=int, default=48)
    parser.add_argument("--out", type=Path, default=Path("docs/img/media"))
    parser.add_argument("--no-mypaint", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)

    specs = sorted(BRUSHES, key=lambda n: (n != "round", n))
    mypaint = []
    if not args.no_mypaint:
        from paint_rl.render.mypaint import MyPaintUnavailable, load_library

        try:
            load_library()
            mypaint = list(MYPAINT_MEDIA)
        except MyPaintUnavailable as exc:
            print(f"skipping MyPaint: {exc}")

    # Stroke samples: every tensor brush, then the MyPaint brushes, one strip each.
    for spec in specs + mypaint:
        medium = make_medium(spec, 100, 400)
        medium.draw(*sample_strokes())
        save(
            medium.image(), args.out / f"strokes_{spec.replace('mypaint:', 'mypaint_').replace('/', '_')}.png"
        )

    source = ImageSource.builtin(("chelsea",))
    pil = Image.fromarray(source.load(0))
    side = min(pil.size)
    pil = pil.crop(((pil.width - side) // 2, 0, (pil.width - side) // 2 + side, side))
    pil = pil.resize((args.size, args.size), Image.LANCZOS)
    target = torch.from_numpy(np.array(pil)).permute(2, 0, 1).float() / 255
    save(target, args.out / "target.png")

    rows = []
    for spec in specs + mypaint:
        medium = Timed(make_medium(spec, args.size, args.size))
        t0 = time.perf_counter()
        losses = greedy_paint(medium, target, args.strokes, candidates=args.candidates, seed=0)
        total = time.perf_counter() - t0
        name = spec.replace("mypaint:", "mypaint_").replace("/", "_")
        save(medium.image(), args.out / f"painted_{name}.png")
        rows.append(
            {
                "medium": spec,
                "image": f"painted_{name}.png",
                "steps": args.strokes,
                "loss_blank": losses[0],
                "loss_final": losses[-1],
                "total_s": total,
                "medium_s": medium.seconds,
            }
        )
        print(
            f"{spec:<30} loss {losses[0]:.4f} -> {losses[-1]:.4f}  {total:6.1f} s  (medium {medium.seconds:.2f} s)"
        )
    (args.out / "gallery.json").write_text(
        json.dumps({"config": {k: str(v) for k, v in vars(args).items()}, "results": rows}, indent=2)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
