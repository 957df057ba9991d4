"""Strokes per second of every painting medium on a 1000 x 800 canvas, in one table.

Each medium paints the same seeded list of random strokes (endpoints anywhere on the canvas, lengths
up to ``--max-length`` px, log-uniform diameters in ``--width-range``, random colours) in one
``draw`` call: the tensor brushes through :func:`paint_rl.render.raster.draw_strokes` (bounding boxes
only), MyPaint through :class:`paint_rl.render.mypaint.MyPaintMedium`. The hard round brush is the
baseline of the same run. ``read ms`` is the time to read the whole canvas back (what a closed
loop pays per observation of the full image).

    PYTHONPATH=. python bench/media_speed.py [--strokes 300] [--out outputs/bench/media_speed.json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import torch

from paint_rl.render.brushes import BRUSHES
from paint_rl.render.media import make_medium

MYPAINT_BRUSHES = ("deevad/brush", "tanda/oil-03-paint", "classic/charcoal")


def random_strokes(n: int, h: int, w: int, max_length: float, width_range: tuple[float, float], seed: int):
    g = torch.Generator().manual_seed(seed)
    p0 = torch.rand(n, 2, generator=g) * torch.tensor([h - 1.0, w - 1.0])
    angle = torch.rand(n, generator=g) * 2 * math.pi
    length = torch.rand(n, generator=g) * max_length
    p1 = p0 + length[:, None] * torch.stack([torch.sin(angle), torch.cos(angle)], 1)
    lo, hi = width_range
    width = torch.exp(math.log(lo) + torch.rand(n, generator=g) * math.log(hi / lo))
    return p0, p1, width, torch.rand(n, 3, generator=g)


def time_medium(spec: str, strokes, h: int, w: int, repeats: int) -> dict:
    best_draw, best_read = math.inf, math.inf
    setup = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        medium = make_medium(spec, h, w)
        setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        medium.draw(*strokes)
        best_draw = min(best_draw, time.perf_counter() - t0)
        t0 = time.perf_counter()
        image = medium.image()
        best_read = min(best_read, time.perf_counter() - t0)
    n = strokes[0].shape[0]
    return {
        "medium": spec,
        "strokes": n,
        "draw_s": best_draw,
        "strokes_per_s": n / best_draw,
        "read_ms": best_read * 1e3,
        "setup_ms": setup * 1e3,
        "painted_fraction": float((image < 0.99).any(0).float().mean()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--strokes", type=int, default=300)
    parser.add_argument("--height", type=int, default=800)
    parser.add_argument("--width", type=int, default=1000)
    parser.add_argument("--max-length", type=float, default=120.0)
    parser.add_argument("--width-range", type=float, nargs=2, default=(2.0, 40.0))
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-mypaint", action="store_true", help="tensor brushes only")
    parser.add_argument("--out", type=Path, default=Path("outputs/bench/media_speed.json"))
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    h, w = args.height, args.width
    strokes = random_strokes(args.strokes, h, w, args.max_length, tuple(args.width_range), args.seed)

    specs = sorted(BRUSHES, key=lambda n: (n != "round", n))
    if not args.no_mypaint:
        from paint_rl.render.mypaint import MyPaintUnavailable, load_library

        try:
            load_library()
            specs += [f"mypaint:{b}" for b in MYPAINT_BRUSHES]
        except MyPaintUnavailable as exc:
            print(f"skipping MyPaint: {exc}")
    rows = [time_medium(spec, strokes, h, w, args.repeats) for spec in specs]
    base = rows[0]["strokes_per_s"]
    print(
        f"{args.strokes} strokes on {w} x {h} (W x H), best of {args.repeats}, torch threads {args.threads}"
    )
    print(f"{'medium':<30} {'strokes/s':>10} {'vs round':>9} {'draw s':>8} {'read ms':>8} {'painted':>8}")
    for r in rows:
        r["vs_round"] = r["strokes_per_s"] / base
        print(
            f"{r['medium']:<30} {r['strokes_per_s']:>10.0f} {r['vs_round']:>8.2f}x {r['draw_s']:>8.3f}"
            f" {r['read_ms']:>8.1f} {r['painted_fraction']:>7.0%}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        k: (list(v) if isinstance(v, tuple) else str(v) if isinstance(v, Path) else v)
        for k, v in vars(args).items()
    }
    meta.update(torch=torch.__version__, machine=platform.machine(), processor=platform.processor())
    args.out.write_text(json.dumps({"config": meta, "results": rows}, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
