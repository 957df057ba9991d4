"""The budget split across scales: the windowed painters under several ``scale_power``, one run.

The windowed painter gives scale ``s`` a share of the stroke budget in proportion to
``s ** -scale_power`` (default 2: the same strokes per window area at every scale). At low budgets
the coarse scales then get too few strokes to cover the canvas. This script paints every image
with each windowed agent (as ``paint-rl paint --agent NAME`` builds it: the bundled policy at its
default proposals, least-squares colours), at each budget, under each power, back to back, one
torch thread, no polish, and prints the mean PSNR, cumulative reward and painting seconds per
agent, budget and power. Each power is painted without the coarsest scale's floor
(``PainterConfig(coarse_floor=False)``), and with ``--floor`` also with it (the painter's default).
``--scales 8,4,2,1`` paints every case with that scale list instead of the painter's.

Images: ``--images`` (scikit-image built-in names, comma-separated, or a file or folder), each
resized to ``--resize WxH`` or cut to its centre ``--crop N`` square first, if asked. The default is
the policy's training images, for choosing a default without the sample, Table 3's paintings or
the benchmark sets.

    PYTHONPATH=. python bench/scale_power.py [--images astronaut,coffee,rocket] [--resize 451x300 | --crop 400]
        [--strokes 300,1000,3000] [--powers 1,1.5,2] [--agents policy,greedy-window]
        [--floor] [--scales 8,4,2,1] [--out outputs/bench/scale_power.json]
"""

from __future__ import annotations

import numpy as np
import torch
from _report import write_json
from small_images import measured, paint, painting_parser
from stop_rule import load_images

from paint_rl.cli.paint import parse_scales


def summarise(rows: list[dict]) -> list[dict]:
    """Per (agent, strokes, power): the images' mean PSNR, reward and seconds."""
    cases: dict[tuple, list] = {}
    for r in rows:
        cases.setdefault((r["agent"], r["strokes"], r["power"], r.get("floor", False)), []).append(r)
    return [
        dict(
            agent=agent,
            strokes=strokes,
            power=power,
            floor=floor,
            images=len(items),
            psnr=float(np.mean([x["psnr"] for x in items])),
            reward=float(np.mean([x["reward"] for x in items])),
            seconds=float(np.mean([x["seconds"] for x in items])),
        )
        for (agent, strokes, power, floor), items in cases.items()
    ]


def main() -> None:
    p = painting_parser(__doc__, "300,1000,3000", "outputs/bench/scale_power.json")
    p.add_argument("--resize", default=None, help="WxH before painting")
    p.add_argument("--crop", type=int, default=None, help="centre N x N square before painting")
    p.add_argument("--powers", default="1,1.5,2")
    p.add_argument("--floor", action="store_true", help="also each power with PainterConfig.coarse_floor")
    p.add_argument(
        "--scales",
        type=parse_scales,
        default=None,
        help="this scale list for every painting, e.g. 8,4,2,1 (default: the painter's)",
    )
    args = p.parse_args()
    scales = args.scales
    torch.set_num_threads(1)
    budgets = [int(v) for v in args.strokes.split(",")]
    powers = [float(v) for v in args.powers.split(",")]
    if min(powers) < 0:
        raise SystemExit("--powers must be >= 0")
    rows = []
    for name, image in load_images(args.images, args.resize, args.crop):
        for agent in args.agents.split(","):
            for strokes in budgets:
                for power, floor in [(pw, fl) for pw in powers for fl in (False, True)[: 1 + args.floor]]:
                    m = paint(image, agent, strokes, scales, scale_power=power, coarse_floor=floor)
                    rows.append(
                        dict(
                            image=name, agent=agent, strokes=strokes, power=power, floor=floor, **measured(m)
                        )
                    )
            print(f"{name} {agent}: done", flush=True)
    table = summarise(rows)
    print(
        f"{'agent':14s} {'strokes':>7s} {'power':>5s} {'floor':>5s} | {'PSNR':>6s} {'reward':>7s} {'seconds':>7s}"
    )
    for t in table:
        print(
            f"{t['agent']:14s} {t['strokes']:7d} {t['power']:5g} {'yes' if t['floor'] else 'no':>5s} | {t['psnr']:6.2f} {t['reward']:7.2f} "
            f"{t['seconds']:7.2f}"
        )
    write_json(
        args.out,
        {
            "images": args.images,
            "resize": args.resize,
            "crop": args.crop,
            "scales": None if scales is None else list(scales),
            "rows": rows,
            "table": table,
        },
    )


if __name__ == "__main__":
    main()
