"""The closed-form scorer's pixel sums with the per-pixel terms pixels last against pixels first, in one run.

Every exact stroke scorer of the project (the greedy search in windows and the env's greedy
expert, ``paint_rl.envs.greedy``; the learned search's proposals and the training search,
``paint_rl.learn.search_bc``; the whole-image search, ``paint_rl.painter.stroke_search``) scores
a candidate by a few sums over the pixels of its coverage ``a`` times per-pixel terms of the
canvas and target (``[d, d x]`` and ``[1, x, x^2]``, ``d = x - t``), two batched matrix products.
:func:`paint_rl.render.geometry.pixel_terms` lays the terms out pixels last (``(n, 6, P)``); before
2026-12-23 they were pixels first (``(n, P, 6)``, kept here as the baseline). The sums are the
same up to float rounding.

* ``ops``: both layouts at the scorers' shapes (``n`` canvases, ``k`` candidates, ``P`` pixels:
  the policy's 8 proposals and the greedy search's 64 candidates on the painter's ~12 windows of
  41 x 41, the training search's 32 candidates on 256 states, the whole-image search's 16 on its
  pooled crops); terms and products together, the same inputs, alternating, the best of
  ``--reps`` rounds of ``--iters`` calls, and the largest difference relative to the largest sum.
* ``paint`` (with ``--paint``): each painter (``--painters``: the greedy search in windows, the
  bundled policy at its defaults, the whole-image greedy search without polish) paints each of
  the training images (scikit-image's ``astronaut``, ``coffee``, ``rocket``: never a benchmark
  set), resized to ``--size`` (``HxW``), with ``--strokes`` strokes, under both layouts, the order
  alternating from image to image: painting time (the painter's own) and PSNR.

One torch thread; ``malloc`` tuned as the commands tune it. Prints a table per part and writes
JSON (``--out``).

    PYTHONPATH=. python bench/pixel_sums.py [--reps 5] [--iters 20] [--paint] [--size 300x451]
        [--strokes 20000] [--painters greedy-window,policy,greedy] [--out outputs/bench/pixel_sums.json]
"""

from __future__ import annotations

import argparse
import contextlib
import time

import torch
from _report import write_json

import paint_rl.envs.greedy as greedy_module
import paint_rl.painter.stroke_search as search_module
from paint_rl.render.geometry import coverage_sums, pixel_terms

#: ``(label, n, k, P)``: the scorers' shapes (the whole-image search's from a 5000-stroke painting
#: of a 300 x 451 training image, where n ran from 3 to 430 crops of 23 x 23 to 35 x 35 pixels).
SHAPES = (
    ("policy painter: 8 proposals, 12 windows", 12, 8, 41 * 41),
    ("greedy in windows: 64 candidates, 12 windows", 12, 64, 41 * 41),
    ("training search: 32 candidates, 256 states", 256, 32, 41 * 41),
    ("whole-image search: 16 candidates, 30 crops of 35 x 35", 30, 16, 35 * 35),
    ("whole-image search: 16 candidates, 400 crops of 25 x 25", 400, 16, 25 * 25),
)

PAINTERS = ("greedy-window", "policy", "greedy")


def pixels_first_terms(x: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The baseline: the per-pixel terms pixels first, ``(n, P, 6)`` and ``(n, P, 7)``."""
    xs = x.flatten(2).transpose(1, 2)
    d = xs - t.flatten(2).transpose(1, 2)
    return torch.cat([d, d * xs], 2), torch.cat([torch.ones_like(xs[..., :1]), xs, xs * xs], 2)


def pixels_first_sums(a: torch.Tensor, terms) -> tuple[torch.Tensor, torch.Tensor]:
    first, second = terms
    return torch.bmm(a, first), torch.bmm(a * a, second)


LAYOUTS = {
    "pixels last": (pixel_terms, coverage_sums),
    "pixels first": (pixels_first_terms, pixels_first_sums),
}


@contextlib.contextmanager
def layout(name: str):
    """Run the project's scorers with the terms laid out as ``name`` says."""
    terms, sums = LAYOUTS[name]
    saved = [(m, m.pixel_terms, m.coverage_sums) for m in (greedy_module, search_module)]
    for module, _, _ in saved:
        module.pixel_terms, module.coverage_sums = terms, sums
    try:
        yield
    finally:
        for module, t, s in saved:
            module.pixel_terms, module.coverage_sums = t, s


def time_ops(reps: int, iters: int, seed: int = 0) -> list[dict]:
    gen = torch.Generator().manual_seed(seed)
    rows = []
    for label, n, k, p in SHAPES:
        x = torch.rand((n, 3, p), generator=gen)
        t = torch.rand((n, 3, p), generator=gen)
        a = torch.rand((n, k, p), generator=gen).sub_(0.5).clamp_(0.0, 1.0)  # zeros and partial cover
        best = dict.fromkeys(LAYOUTS, float("inf"))
        out = {}
        for r in range(reps):
            order = list(LAYOUTS) if r % 2 == 0 else list(reversed(LAYOUTS))
            for name in order:
                terms, sums = LAYOUTS[name]
                out[name] = sums(a, terms(x, t))
                start = time.perf_counter()
                for _ in range(iters):
                    sums(a, terms(x, t))
                best[name] = min(best[name], (time.perf_counter() - start) / iters)
        scale = max(float(out["pixels first"][i].abs().max()) for i in range(2))
        diff = max(float((out["pixels last"][i] - out["pixels first"][i]).abs().max()) for i in range(2))
        rows.append(
            {
                "shape": label,
                "n": n,
                "k": k,
                "pixels": p,
                "pixels_first_ms": best["pixels first"] * 1e3,
                "pixels_last_ms": best["pixels last"] * 1e3,
                "speedup": best["pixels first"] / best["pixels last"],
                "relative_difference": diff / max(scale, 1e-30),
            }
        )
    return rows


def training_image(name: str, size: tuple[int, int]) -> torch.Tensor:
    import numpy as np
    import skimage.data
    from skimage.transform import resize

    image = resize(getattr(skimage.data, name)(), size, anti_aliasing=True)
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().contiguous()


def time_paint(painters: list[str], size: tuple[int, int], strokes: int) -> list[dict]:
    from paint_rl.painter.agents import DEFAULT_PROPOSALS, PolicyAgent, make_agent
    from paint_rl.painter.metrics import image_metrics
    from paint_rl.painter.painter import Painter, PainterConfig

    options = PolicyAgent.from_checkpoint().options
    window_config = PainterConfig.for_policy(options, polish=0)  # as bench/runtime_target.py paints
    makers = {
        "greedy-window": lambda: make_agent("greedy-window", seed=0),
        "policy": lambda: make_agent("policy", policy_color="optimal", proposals=DEFAULT_PROPOSALS, seed=0),
        "greedy": lambda: make_agent("greedy", seed=0),
    }
    rows = []
    for i, image in enumerate(("astronaut", "coffee", "rocket")):
        target = training_image(image, size)
        for painter in painters:
            config = PainterConfig(polish=0) if painter == "greedy" else window_config
            order = list(LAYOUTS) if i % 2 == 0 else list(reversed(LAYOUTS))
            for name in order:
                with layout(name):
                    result = Painter(makers[painter](), config, seed=0).paint(target, strokes)
                m = image_metrics(result.image, result.target, initial_loss=result.initial_loss)
                rows.append(
                    {
                        "image": image,
                        "painter": painter,
                        "layout": name,
                        "seconds": result.seconds,
                        "psnr": m["psnr"],
                        "strokes": len(result.strokes),
                    }
                )
                print(f"{image} {painter} {name}: {result.seconds:.1f} s, {m['psnr']:.2f} dB", flush=True)
    return rows


def summarise_paint(rows: list[dict], painters: list[str]) -> list[dict]:
    out = []
    for painter in painters:
        mine = [r for r in rows if r["painter"] == painter]
        row = {"painter": painter}
        for name in LAYOUTS:
            runs = [r for r in mine if r["layout"] == name]
            row[f"{name}/seconds"] = sum(r["seconds"] for r in runs)
            row[f"{name}/psnr"] = sum(r["psnr"] for r in runs) / len(runs)
        row["speedup"] = row["pixels first/seconds"] / row["pixels last/seconds"]
        out.append(row)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--paint", action="store_true", help="also paint the training images both ways")
    parser.add_argument("--size", default="300x451", help="paint: the images' size, HxW")
    parser.add_argument("--strokes", type=int, default=20000)
    parser.add_argument("--painters", default=",".join(PAINTERS))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="outputs/bench/pixel_sums.json")
    args = parser.parse_args()
    if args.reps < 1 or args.iters < 1 or args.strokes < 1:
        parser.error("--reps, --iters and --strokes must be >= 1")
    painters = [p.strip() for p in args.painters.split(",") if p.strip()]
    if not painters or set(painters) - set(PAINTERS):
        parser.error(f"--painters: a comma list of {', '.join(PAINTERS)}, got {args.painters!r}")
    try:
        size = tuple(int(v) for v in args.size.lower().split("x"))
        assert len(size) == 2 and min(size) >= 64
    except (ValueError, AssertionError):
        parser.error(f"--size: HxW, each at least 64, got {args.size!r}")
    torch.set_num_threads(args.threads)
    from paint_rl.cli.allocator import tune_allocator

    tune_allocator()
    ops = time_ops(args.reps, args.iters)
    print("| shape | pixels first, ms | pixels last, ms | speed-up | relative difference |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in ops:
        print(
            f"| {r['shape']} | {r['pixels_first_ms']:.3f} | {r['pixels_last_ms']:.3f} | "
            f"{r['speedup']:.2f}x | {r['relative_difference']:.1e} |"
        )
    payload = {"threads": args.threads, "ops": ops}
    if args.paint:
        rows = time_paint(painters, size, args.strokes)
        summary = summarise_paint(rows, painters)
        print(
            f"\n{size[0]} x {size[1]}, {args.strokes} strokes, 3 training images (seconds summed, PSNR mean):"
        )
        print("| painter | pixels first: s, dB | pixels last: s, dB | speed-up |")
        print("| --- | --- | --- | ---: |")
        for r in summary:
            print(
                f"| {r['painter']} | {r['pixels first/seconds']:.1f}, {r['pixels first/psnr']:.2f} | "
                f"{r['pixels last/seconds']:.1f}, {r['pixels last/psnr']:.2f} | {r['speedup']:.2f}x |"
            )
        payload.update(size=list(size), strokes=args.strokes, paintings=rows, paint=summary)
    write_json(args.out, payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
