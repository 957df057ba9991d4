"""The whole-image search's grid margins: main's search against the search as it was at a commit.

Until session 28 the search stored its full-resolution grids (canvas, target, mask, error) with a
margin as wide as its first strokes reach, about half the image's short side on every side, so
that strokes could be drawn in regions reaching past the image. Now strokes are drawn in regions
inside the image and the margin only covers the crops at pool factor 1 and the coarsest factor's
rounding. This bench paints each case with both searches in one process (``--rev``'s
``paint_rl/painter/stroke_search.py`` read with ``git show``: it needs a git checkout),
alternately, one torch thread, ``Painter(..., PainterConfig(polish=0), workers=1)``, checks that
the two paintings and stroke lists are the same to the last bit, and reports each search's
median time, the time ratio (new / old, median of the rounds) and the grids' bytes.

    PYTHONPATH=. python bench/search_margins.py [--images astronaut,coffee,rocket] \
        [--cases 1000x800:20000,640x480:2000,2000x1500:5000] [--rounds 3] [--rev 8e5ecc3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from _report import write_json
from outputs_speed import _module_at
from PIL import Image
from stop_rule import load_images

from paint_rl.painter.painter import Painter, PainterConfig
from paint_rl.painter.stroke_search import StrokeSearch


def parse_cases(text: str) -> list[tuple[int, int, int]]:
    """``WxH:STROKES,...`` as ``(width, height, strokes)`` triples."""
    try:
        out = []
        for item in text.split(","):
            size, strokes = item.lower().split(":")
            w, h = size.split("x")
            out.append((int(w), int(h), int(strokes)))
    except ValueError:
        raise argparse.ArgumentTypeError(f"cases are WxH:STROKES,...; got {text!r}") from None
    if any(min(case) < 1 for case in out):
        raise argparse.ArgumentTypeError(f"sizes and strokes must be positive; got {text!r}")
    return out


def resized_cases(images: str, cases: list[tuple[int, int, int]]):
    """``(name, width, height, strokes, target)`` for each image of ``images`` resized (bicubic) to
    each case's size, the target a ``(3, H, W)`` float tensor in [0, 1]."""
    for name, image in load_images(images, None, None):
        for w, h, strokes in cases:
            pixels = np.asarray(Image.fromarray(image).resize((w, h), Image.BICUBIC))
            yield name, w, h, strokes, torch.from_numpy(pixels.copy()).permute(2, 0, 1).float() / 255


def grid_bytes(search) -> int:
    """Bytes of the search's full-resolution grids (with their margins)."""
    return sum(
        g.buf.numel() * g.buf.element_size() for g in (search.canvas, search.tgt, search.inside, search.sq)
    )


def paint_once(search, target: torch.Tensor, strokes: int) -> tuple[float, object]:
    start = time.perf_counter()
    result = Painter(search, PainterConfig(polish=0), seed=0, workers=1).paint(target, strokes)
    return time.perf_counter() - start, result


def compare(old_class, target: torch.Tensor, strokes: int, rounds: int) -> dict:
    """Both searches on ``target``, alternately; raises if their paintings differ."""
    seconds = {"old": [], "new": []}
    results, grids = {}, {}
    for r in range(rounds):
        for which in ("old", "new") if r % 2 == 0 else ("new", "old"):
            search = (old_class if which == "old" else StrokeSearch)(seed=0)
            took, results[which] = paint_once(search, target, strokes)
            seconds[which].append(took)
            grids[which] = grid_bytes(search)
    a, b = results["old"], results["new"]
    same = torch.equal(a.image, b.image) and all(
        torch.equal(getattr(a.strokes, k), getattr(b.strokes, k)) for k in a.strokes._tensor_fields()
    )
    if not same:
        raise SystemExit("the two searches painted different paintings")
    return {
        "strokes": len(b.strokes),
        "old_seconds": statistics.median(seconds["old"]),
        "new_seconds": statistics.median(seconds["new"]),
        "ratio": statistics.median(n / o for n, o in zip(seconds["new"], seconds["old"], strict=True)),
        "old_grid_bytes": grids["old"],
        "new_grid_bytes": grids["new"],
        "same": same,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", default="astronaut,coffee,rocket")
    parser.add_argument(
        "--cases", type=parse_cases, default=parse_cases("1000x800:20000,640x480:2000,2000x1500:5000")
    )
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--rev", default="8e5ecc3", help="the commit of the old search (default 8e5ecc3)")
    parser.add_argument("--out", default="outputs/bench/search_margins.json")
    args = parser.parse_args()
    if args.rounds < 1:
        raise SystemExit("--rounds must be >= 1")
    torch.set_num_threads(1)
    old = _module_at(args.rev, "paint_rl/painter/stroke_search.py", "old_stroke_search")

    class OldSearch(old.StrokeSearch, StrokeSearch):  # the old methods; the painter's type checks hold
        pass

    rows = []
    for name, w, h, strokes, target in resized_cases(args.images, args.cases):
        row = dict(
            image=name,
            width=w,
            height=h,
            budget=strokes,
            **compare(OldSearch, target, strokes, args.rounds),
        )
        rows.append(row)
        print(
            f"{name} {w} x {h}, {strokes} strokes: {row['old_seconds']:.2f} > {row['new_seconds']:.2f} s "
            f"(ratio {row['ratio']:.3f}), grids {row['old_grid_bytes'] / 2**20:.0f} > "
            f"{row['new_grid_bytes'] / 2**20:.0f} MiB, same painting",
            flush=True,
        )
    print(f"\n{'size':>11s} {'strokes':>7s} | {'time ratio (median)':>19s} {'grids MiB old > new':>20s}")
    for w, h, strokes in args.cases:
        mine = [r for r in rows if (r["width"], r["height"], r["budget"]) == (w, h, strokes)]
        if not mine:
            continue
        ratio = statistics.median(r["ratio"] for r in mine)
        old_mib = statistics.median(r["old_grid_bytes"] for r in mine) / 2**20
        new_mib = statistics.median(r["new_grid_bytes"] for r in mine) / 2**20
        print(f"{w:>5d} x {h:<5d} {strokes:7d} | {ratio:19.3f} {old_mib:9.0f} > {new_mib:<9.0f}")
    write_json(args.out, {"rev": args.rev, "images": args.images, "rounds": args.rounds, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
