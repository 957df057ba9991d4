"""When the windowed painter retires a window: the policy's rules against the greedy agent, one run.

Each painter paints every image from a white canvas with the same stroke budget, one after
another in this process, on one torch thread, with the bundled policy's painter options (as
``paint-rl paint --agent policy`` runs it):

* ``critic``: the paper's runtime rule (``PolicyAgent(stop="critic")``): a window is retired once
  the critic predicts a negative return; every chosen stroke is painted.
* ``gain:R``: ``PolicyAgent(stop="gain", stop_ratio=R)``: a window is retired, its stroke not
  painted, once that stroke would lower the window's loss by less than ``R`` times the batch's mean
  gain (``gain:0``: by nothing); the critic is not run.
* ``greedy-window``: the windowed greedy search (``GreedyAgent``, k = 64), the reference.
* ``greedy-window:R``: the same search under the gain rule with ratio ``R``
  (``GreedyAgent(stop_ratio=R)``, ``--agent greedy-window --stop-ratio R``: its best candidate
  painted only if it gains at least ``R`` times the batch's mean best gain), to tell the rule's
  share from the policy's.

Images: ``--images`` (scikit-image built-in names, comma-separated, or a file or folder); each is
resized to ``--resize WxH`` or cut to its centre ``--crop N`` square first, if asked. The default
is the policy's training images (astronaut, coffee, rocket), for choosing the rule's default
without the sample, Table 3's paintings or the benchmark sets.

    PYTHONPATH=. python bench/stop_rule.py [--images astronaut,coffee,rocket] [--resize 451x300]
        [--crop 400] [--strokes 20000] [--proposals 8] [--rules critic,gain:0,gain:0.1,gain:0.5,greedy-window:0.1]
        [--no-greedy] [--out outputs/bench/stop_rule.json]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from _report import write_json

from paint_rl.envs.data import BUILTIN_NAMES, ImageSource


def load_images(spec: str, resize: str | None, crop: int | None) -> list[tuple[str, np.ndarray]]:
    from PIL import Image

    names = spec.split(",")
    source = ImageSource.builtin(names) if set(names) <= set(BUILTIN_NAMES) else ImageSource.from_spec(spec)
    out = []
    for i, name in enumerate(source.names):
        image = source.load(i)
        if resize:
            w, h = (int(v) for v in resize.lower().split("x"))
            image = np.asarray(Image.fromarray(image).resize((w, h), Image.BICUBIC))
        if crop:
            h, w = image.shape[:2]
            if min(h, w) < crop:
                raise SystemExit(f"{name}: {w} x {h} is smaller than --crop {crop}")
            r, c = (h - crop) // 2, (w - crop) // 2
            image = image[r : r + crop, c : c + crop]
        out.append((name, np.ascontiguousarray(image)))
    return out


def make_painter(spec: str, proposals: int, seed: int):
    from paint_rl.painter.agents import GreedyAgent, PolicyAgent

    if spec == "greedy-window":
        return GreedyAgent(k=64, seed=seed)
    if spec.startswith("greedy-window:"):
        return GreedyAgent(k=64, stop_ratio=float(spec.partition(":")[2]), seed=seed)
    if spec == "critic":
        return PolicyAgent.from_checkpoint(color="optimal", proposals=proposals, stop="critic", seed=seed)
    rule, _, ratio = spec.partition(":")
    if rule != "gain":
        raise SystemExit(f"unknown rule {spec!r}: critic, gain:R, greedy-window or greedy-window:R")
    return PolicyAgent.from_checkpoint(
        color="optimal", proposals=proposals, stop="gain", stop_ratio=float(ratio or 0), seed=seed
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", default="astronaut,coffee,rocket")
    parser.add_argument("--resize", default=None, help="WxH, e.g. 451x300 (the sample's size)")
    parser.add_argument("--crop", type=int, default=None, help="centre square of this side")
    parser.add_argument("--strokes", type=int, default=20000)
    parser.add_argument("--proposals", type=int, default=8)
    parser.add_argument("--rules", default="critic,gain:0,gain:0.1,gain:0.5")
    parser.add_argument("--no-greedy", action="store_true", help="leave out the greedy-window row")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="outputs/bench/stop_rule.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    from paint_rl.cli.allocator import tune_allocator

    tune_allocator()  # as the paint-rl commands run (PAINT_RL_MALLOC=default: glibc's defaults)

    from paint_rl.painter.agents import PolicyAgent
    from paint_rl.painter.painter import PainterConfig, paint_image

    images = load_images(args.images, args.resize, args.crop)
    options = PolicyAgent.from_checkpoint().options  # the policy's painter settings, for every row
    config = PainterConfig.for_policy(options)
    specs = args.rules.split(",") + ([] if args.no_greedy else ["greedy-window"])
    rows = []
    for spec in specs:
        per = []
        for name, image in images:
            agent = make_painter(spec, args.proposals, args.seed)
            start = time.perf_counter()
            with torch.no_grad():
                m = paint_image(
                    image, agent=agent, strokes=args.strokes, config=config, seed=args.seed, gif=False
                )
            per.append(
                {
                    "image": name,
                    "psnr": m["psnr"],
                    "cumulative_reward": m["cumulative_reward"],
                    "strokes": m["strokes"],
                    "seconds": m["seconds"],
                    "wall": time.perf_counter() - start,
                }
            )
        row = {
            "painter": spec,
            "psnr": float(np.mean([p["psnr"] for p in per])),
            "cumulative_reward": float(np.mean([p["cumulative_reward"] for p in per])),
            "strokes": int(min(p["strokes"] for p in per)),
            "seconds": float(np.mean([p["seconds"] for p in per])),
            "images": per,
        }
        rows.append(row)
        print(
            f"{spec:14s} PSNR {row['psnr']:6.2f} dB  cum. reward {row['cumulative_reward']:7.3f} %  "
            f"{row['seconds']:6.2f} s  (fewest strokes {row['strokes']})",
            flush=True,
        )
    base = next((r for r in rows if r["painter"] == "greedy-window"), None)
    print(f"\n| painter | PSNR (dB) | cum. reward (%) | s / image |{' time / greedy |' if base else ''}")
    print(f"| --- | ---: | ---: | ---: |{' ---: |' if base else ''}")
    for r in rows:
        ratio = f" {r['seconds'] / base['seconds']:.2f} |" if base else ""
        print(
            f"| {r['painter']} | {r['psnr']:.2f} | {r['cumulative_reward']:.3f} | {r['seconds']:.2f} |{ratio}"
        )
    write_json(
        args.out,
        {
            "images": [n for n, _ in images],
            "resize": args.resize,
            "crop": args.crop,
            "strokes": args.strokes,
            "proposals": args.proposals,
            "threads": args.threads,
            "rows": rows,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
