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

* ``train`` (with ``--train N``): ``algo=search`` with the bundled policy's recipe (the training
  images' patches, augmented, image starts, gain ascent scaled by the searched gain; fresh
  networks, seed 0) for ``N`` iterations under each layout, ``--train-rounds`` times, the order
  alternating from round to round: the median seconds of an iteration's collection (the search
  policy scores 16 proposals and 16 uniform strokes a state) and of its updates, the layouts'
  speed-up, and each layout's first cloning loss (the layouts round differently, so a near tie
  in the search may go the other way: close, not equal).

One torch thread; ``malloc`` tuned as the commands tune it. Prints a table per part and writes
JSON (``--out``).

    PYTHONPATH=. python bench/pixel_sums.py [--reps 5] [--iters 20] [--paint] [--size 300x451]
        [--strokes 20000] [--painters greedy-window,policy,greedy] [--train N] [--train-rounds 2]
        [--out outputs/bench/pixel_sums.json]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from pathlib import Path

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


#: ``algo=search`` as the bundled policy was trained (``docs/training.md``), less its warm start.
TRAIN_OVERRIDES = (
    "algo=search",
    "env.start=image",
    "env.augment=true",
    "env.n_patches=32768",
    "algo.search_lr=3e-4",
    "algo.search_gain_weight=10",
    "algo.search_gain_hinge=10",
    "algo.search_gain_scale=search",
    "logger.progress_bar=false",
    "seed=0",
)


def time_train(iterations: int, rounds: int, out_dir: str, overrides: tuple[str, ...] = ()) -> list[dict]:
    """Per layout and round: ``algo=search`` for ``iterations`` iterations from the same fresh state
    (``overrides``: more Hydra overrides); each iteration's collection and update seconds and its
    cloning loss."""
    from hydra import compose, initialize_config_dir

    from paint_rl.train.config import CONFIG_DIR, register_configs
    from paint_rl.train.search import search_phase
    from paint_rl.train.session import build_state

    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*TRAIN_OVERRIDES, f"out_dir={out_dir}", *overrides])
    frames = iterations * int(cfg.collector.frames_per_batch)
    rows = []
    for r in range(rounds):
        order = list(LAYOUTS) if r % 2 == 0 else list(reversed(LAYOUTS))
        for name in order:
            torch.manual_seed(0)
            state = build_state(cfg)
            seen: list[dict] = []
            with layout(name):
                search_phase(state, cfg, frames, callback=lambda _s, m, seen=seen: seen.append(dict(m)))
            for i, m in enumerate(seen):
                rows.append(
                    {
                        "round": r,
                        "layout": name,
                        "iteration": i,
                        "collect_s": m["time/collect"],
                        "update_s": m["time/update"],
                        "bc_loss": m["train/bc_loss"],
                    }
                )
            print(
                f"train round {r} {name}: "
                + ", ".join(f"{m['time/collect']:.1f} + {m['time/update']:.1f} s" for m in seen),
                flush=True,
            )
    return rows


def summarise_train(rows: list[dict]) -> dict:
    out: dict = {}
    for name in LAYOUTS:
        mine = [r for r in rows if r["layout"] == name]
        out[f"{name}/collect_s"] = statistics.median(r["collect_s"] for r in mine)
        out[f"{name}/update_s"] = statistics.median(r["update_s"] for r in mine)
        out[f"{name}/iteration_s"] = statistics.median(r["collect_s"] + r["update_s"] for r in mine)
    for part in ("collect", "iteration"):
        out[f"{part}_speedup"] = out[f"pixels first/{part}_s"] / out[f"pixels last/{part}_s"]
    # the layouts round differently, so a near tie in the search can go the other way: the data,
    # and so the losses, may differ a little (not the work)
    out["first_bc_loss"] = {
        r["layout"]: r["bc_loss"] for r in rows if r["round"] == 0 and r["iteration"] == 0
    }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--paint", action="store_true", help="also paint the training images both ways")
    parser.add_argument("--size", default="300x451", help="paint: the images' size, HxW")
    parser.add_argument("--strokes", type=int, default=20000)
    parser.add_argument("--painters", default=",".join(PAINTERS))
    parser.add_argument("--train", type=int, default=0, help="also train algo=search N iterations each way")
    parser.add_argument("--train-rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="outputs/bench/pixel_sums.json")
    args = parser.parse_args()
    if args.reps < 1 or args.iters < 1 or args.strokes < 1:
        parser.error("--reps, --iters and --strokes must be >= 1")
    if args.train < 0 or args.train_rounds < 1:
        parser.error("--train must be >= 0 and --train-rounds >= 1")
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
    if args.train:
        rows = time_train(args.train, args.train_rounds, str(Path(args.out).with_suffix("")) + "_runs")
        train = summarise_train(rows)
        print(
            f"\nalgo=search, {args.train} iterations x {args.train_rounds} rounds each way (median s an iteration):"
        )
        print("| layout | collection | updates | iteration |")
        print("| --- | ---: | ---: | ---: |")
        for name in LAYOUTS:
            print(
                f"| {name} | {train[f'{name}/collect_s']:.2f} | {train[f'{name}/update_s']:.2f} | "
                f"{train[f'{name}/iteration_s']:.2f} |"
            )
        print(
            f"speed-up: collection {train['collect_speedup']:.2f}x, iteration {train['iteration_speedup']:.2f}x; "
            "first cloning loss: "
            + ", ".join(f"{name} {loss:.5f}" for name, loss in train["first_bc_loss"].items())
        )
        payload.update(train_iterations=args.train, train_rounds=rows, train=train)
    write_json(args.out, payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
