"""Low budgets: the windowed painters with the coarsest scale chosen by the budget or not, one run.

The painter's scales are powers of two from the largest window whose side is at most half the
image's short side. With the coarsest scale's floor (``PainterConfig.coarse_floor``, the default)
that scale gets at least the strokes to visit each of its window tiles once, but never more than
half the budget: at 300 strokes on 451 x 300 its 24 tiles of 82 px would need 240, and the canvas
keeps white gaps. :meth:`PainterConfig.scales_for` with the budget now goes one scale coarser
while half the budget cannot pay that visit, as long as the window fits the image's short side.
This script paints every image, at every size and budget, with each windowed agent (as
``paint-rl paint --agent NAME`` builds it: the bundled policy at its default proposals,
least-squares colours) under two scale lists:

* ``before``: :meth:`PainterConfig.scales_for` without the budget (the rule before);
* ``default``: with it (the painter's default).

Where the two lists are the same the case is painted once and reported as unchanged. Both lists
paint with the floor. One torch thread, no polish, the two lists of a case back to back.

Sizes (``--sizes``): ``WxH`` resizes each image (bicubic), ``N`` cuts its centre ``N`` square
(images narrower than that are left out at that size).
The default images are the policy's training images, for choosing a default without the sample,
Table 3's paintings or the benchmark sets.

    PYTHONPATH=. python bench/coarse_top.py [--images astronaut,coffee,rocket] [--sizes 451x300,400,640x480]
        [--strokes 100,300,1000] [--agents policy,greedy-window] [--out outputs/bench/coarse_top.json]
        [--figure docs/img/coarse_top.png]

``--figure``: the first image at the first size and budget, painted by the first agent, as
target | before | default, as a PNG.
"""

from __future__ import annotations

import numpy as np
import torch
from _report import write_json
from small_images import compared, figure, measured, paint, painting_parser
from stop_rule import load_images


def scale_lists(height: int, width: int, strokes: int) -> dict[str, tuple[int, ...]]:
    """``{"before": ..., "default": ...}``: the scales without and with the budget."""
    from paint_rl.painter.painter import PainterConfig

    config = PainterConfig()
    return {"before": config.scales_for(height, width), "default": config.scales_for(height, width, strokes)}


def summarise(rows: list[dict]) -> list[dict]:
    """Per (agent, size, budget): each list's mean PSNR, reward and seconds over the images, and
    how many images the default won (PSNR)."""
    cases: dict[tuple, dict] = {}
    for r in rows:
        cases.setdefault((r["agent"], r["size"], r["strokes"]), {}).setdefault(r["scales"], []).append(r)
    out = []
    for (agent, size, strokes), by in cases.items():
        before = by["before"]
        default = by.get("default", before)  # the same list: painted once
        out.append(
            dict(
                agent=agent,
                size=size,
                strokes=strokes,
                changed="default" in by,
                scales_before=before[0]["scale_list"],
                scales_default=default[0]["scale_list"],
                **compared("before", before, default),
            )
        )
    return out


def load(images: str, size: str) -> list[tuple[str, np.ndarray]]:
    """The images at ``size``: ``WxH`` resized, ``N`` their centre square (images narrower than
    ``N`` are left out, said on stdout)."""
    if "x" in size.lower():
        return load_images(images, size, None)
    crop, out = int(size), []
    for name, image in load_images(images, None, None):
        h, w = image.shape[:2]
        if min(h, w) < crop:
            print(f"{name}: {w} x {h} is narrower than {crop}, left out at size {size}")
            continue
        r, c = (h - crop) // 2, (w - crop) // 2
        out.append((name, np.ascontiguousarray(image[r : r + crop, c : c + crop])))
    return out


def main() -> None:
    p = painting_parser(__doc__, "100,300,1000", "outputs/bench/coarse_top.json")
    p.add_argument("--sizes", default="451x300,400,640x480")
    p.add_argument("--figure", default=None, help="PNG: target | before | default (first case)")
    args = p.parse_args()
    torch.set_num_threads(1)
    budgets = [int(v) for v in args.strokes.split(",")]
    if args.figure:
        name, image = load(args.images, args.sizes.split(",")[0])[0]
        lists = scale_lists(*image.shape[:2], budgets[0])
        figure(image, args.agents.split(",")[0], budgets[0], args.figure, True, tuple(lists.items()), 1)
    rows = []
    for size in args.sizes.split(","):
        for name, image in load(args.images, size):
            h, w = image.shape[:2]
            for agent in args.agents.split(","):
                for strokes in budgets:
                    lists = scale_lists(h, w, strokes)
                    if lists["default"] == lists["before"]:
                        del lists["default"]
                    for label, scales in lists.items():
                        m = paint(image, agent, strokes, scales)
                        rows.append(
                            dict(
                                image=name,
                                size=size,
                                agent=agent,
                                strokes=strokes,
                                scales=label,
                                **measured(m),
                            )
                        )
                    print(
                        f"{name} {size} {agent} {strokes}: {', '.join(map(str, lists.values()))}", flush=True
                    )
    table = summarise(rows)
    print(
        f"{'agent':14s} {'size':>8s} {'strokes':>7s} | {'scales':>18s} | {'PSNR':>13s} | "
        f"{'reward':>13s} | {'wins':>5s} | {'seconds':>11s}"
    )
    for t in table:
        scales = (
            "unchanged"
            if not t["changed"]
            else (f"{','.join(map(str, t['scales_before']))} > {','.join(map(str, t['scales_default']))}")
        )
        print(
            f"{t['agent']:14s} {t['size']:>8s} {t['strokes']:7d} | {scales:>18s} | "
            f"{t['psnr_before']:6.2f} {t['psnr_default']:6.2f} | {t['reward_before']:6.2f} {t['reward_default']:6.2f} | "
            f"{t['default_wins']:2d}/{t['images']:<2d} | {t['seconds_before']:5.2f} {t['seconds_default']:5.2f}"
        )
    write_json(args.out, {"images": args.images, "sizes": args.sizes, "rows": rows, "table": table})


if __name__ == "__main__":
    main()
