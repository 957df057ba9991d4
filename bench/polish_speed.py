"""The polish's time and memory: main's ``paint_rl.painter.polish`` against the polish at a commit.

Each case is a training image resized (bicubic) to ``WxH``, painted once with ``STROKES`` strokes by
the whole-image search alone (``PainterConfig(polish=0)``, seed 0, one thread); its stroke list is
then polished as ``paint-rl paint`` polishes it by default (up to ``--steps`` steps under the
painter's work budget, ``POLISH_WORK``), by main's polish and by the polish at ``--rev`` (its
``paint_rl/painter/polish.py`` read with ``git show``: it needs a git checkout). Every polish runs
in a fresh process (one torch thread, ``malloc`` tuned as the ``paint-rl`` commands tune it),
alternately old and new for ``--rounds`` rounds, so that each reports its own time and its
process's peak resident memory (``ru_maxrss``) before and after the polish. The table gives the
median times, their ratio (new / old, median of the rounds), the polish's own peak (after less
before: 0 where the painting's set-up had peaked higher) and the two losses (the same up to float
rounding: the arithmetic is the same, only where it is done and how it is summed changed). The
times include what a polish's first use in a process costs, as in ``paint-rl paint`` (until
session 29, ``torch.optim.Adam`` importing ``torch._dynamo``: 1 to 2 s).

    PYTHONPATH=. python bench/polish_speed.py [--images astronaut,coffee,rocket] \
        [--cases 400x400:1000,1155x866:2000] [--rounds 3] [--steps 60] [--no-budget] [--rev 0154af9] [--out ...]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from _report import write_json
from search_margins import parse_cases, resized_cases

ROOT = Path(__file__).resolve().parents[1]
GIB = 2**30


def _rss() -> int:
    """This process's peak resident memory so far, in bytes (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child(which: str, rev: str, strokes_file: str, target_file: str, steps: int, budget: bool) -> None:
    """One polish in this process; prints its JSON result line."""
    from paint_rl.cli.allocator import tune_allocator

    tune_allocator()  # as the paint-rl commands do at start
    torch.set_num_threads(1)
    from paint_rl.painter.painter import POLISH_WORK
    from paint_rl.render.strokes import StrokeList

    if which == "old":
        from outputs_speed import _module_at

        polish = _module_at(rev, "paint_rl/painter/polish.py", "old_polish").polish
    else:
        from paint_rl.painter.polish import polish
    strokes = StrokeList.load(strokes_file)
    target = torch.load(target_file, weights_only=True)
    before = _rss()
    start = time.perf_counter()
    out = polish(strokes, target, steps=steps, work=POLISH_WORK if budget else None)
    seconds = time.perf_counter() - start
    print(
        json.dumps(
            {
                "seconds": seconds,
                "steps": out.steps,
                "loss_before": out.loss_before,
                "loss_after": out.loss_after,
                "rss_before": before,
                "rss_peak": _rss(),
            }
        )
    )


def run_child(which: str, rev: str, strokes_file: Path, target_file: Path, steps: int, budget: bool) -> dict:
    cmd = [sys.executable, __file__, "--child", which, "--rev", rev, "--steps", str(steps)]
    cmd += [] if budget else ["--no-budget"]
    cmd += ["--strokes-file", str(strokes_file), "--target-file", str(target_file)]
    env = {"PYTHONPATH": f"{ROOT}:{ROOT / 'bench'}", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if done.returncode:
        raise SystemExit(f"the {which} polish failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare(
    target: torch.Tensor, strokes: int, rounds: int, rev: str, steps: int, folder: Path, budget: bool = True
) -> dict:
    """The search's painting of ``target``, polished by both polishes alternately in fresh processes."""
    from paint_rl.painter.painter import Painter, PainterConfig
    from paint_rl.painter.stroke_search import StrokeSearch

    torch.set_num_threads(1)
    painted = Painter(StrokeSearch(seed=0), PainterConfig(polish=0), seed=0, workers=1).paint(target, strokes)
    strokes_file = painted.strokes.save(folder / "strokes.npz")
    target_file = folder / "target.pt"
    torch.save(target, target_file)
    runs: dict[str, list[dict]] = {"old": [], "new": []}
    for r in range(rounds):
        for which in ("old", "new") if r % 2 == 0 else ("new", "old"):
            runs[which].append(run_child(which, rev, strokes_file, target_file, steps, budget))
    row = {"strokes": len(painted.strokes)}
    for which, mine in runs.items():
        row[f"{which}_seconds"] = statistics.median(m["seconds"] for m in mine)
        row[f"{which}_peak_gib"] = statistics.median(m["rss_peak"] for m in mine) / GIB
        row[f"{which}_own_gib"] = statistics.median(m["rss_peak"] - m["rss_before"] for m in mine) / GIB
        row[f"{which}_loss_after"] = mine[0]["loss_after"]
        row[f"{which}_steps"] = mine[0]["steps"]
    row["loss_before"] = runs["new"][0]["loss_before"]
    row["ratio"] = statistics.median(
        n["seconds"] / o["seconds"] for n, o in zip(runs["new"], runs["old"], strict=True)
    )
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", default="astronaut,coffee,rocket")
    parser.add_argument("--cases", type=parse_cases, default=parse_cases("400x400:1000,1155x866:2000"))
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=60, help="the most steps (the painter's default 60)")
    parser.add_argument(
        "--no-budget", action="store_true", help="exactly --steps steps, without the painter's work budget"
    )
    parser.add_argument("--rev", default="0154af9", help="the commit of the old polish (default 0154af9)")
    parser.add_argument("--out", default="outputs/bench/polish_speed.json")
    parser.add_argument("--child", choices=("old", "new"), help=argparse.SUPPRESS)
    parser.add_argument("--strokes-file", help=argparse.SUPPRESS)
    parser.add_argument("--target-file", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.rev, args.strokes_file, args.target_file, args.steps, not args.no_budget)
        return 0
    if args.rounds < 1 or args.steps < 1:
        raise SystemExit("--rounds and --steps must be >= 1")
    rows = []
    with tempfile.TemporaryDirectory(prefix="polish_speed_") as tmp:
        for name, w, h, strokes, target in resized_cases(args.images, args.cases):
            row = dict(
                image=name,
                width=w,
                height=h,
                **compare(target, strokes, args.rounds, args.rev, args.steps, Path(tmp), not args.no_budget),
            )
            rows.append(row)
            print(
                f"{name} {w} x {h}, {strokes} strokes, {row['new_steps']} steps: "
                f"{row['old_seconds']:.2f} > {row['new_seconds']:.2f} s (ratio {row['ratio']:.3f}), "
                f"own peak {row['old_own_gib']:.2f} > {row['new_own_gib']:.2f} GiB, "
                f"L2 {row['loss_before']:.6f} > {row['old_loss_after']:.7f} / {row['new_loss_after']:.7f}",
                flush=True,
            )
    print(
        f"\n{'size':>11s} {'strokes':>7s} | {'time ratio':>10s} {'old s':>7s} {'new s':>7s}"
        f" {'own peak GiB old > new':>23s} {'process peak GiB old > new':>27s}"
    )
    for w, h, strokes in args.cases:
        mine = [r for r in rows if (r["width"], r["height"]) == (w, h) and r["strokes"] <= strokes]
        if not mine:
            continue
        med = {k: statistics.median(r[k] for r in mine) for k in mine[0] if isinstance(mine[0][k], float)}
        print(
            f"{w:>5d} x {h:<5d} {strokes:7d} | {med['ratio']:10.3f} {med['old_seconds']:7.2f} {med['new_seconds']:7.2f}"
            f" {med['old_own_gib']:11.2f} > {med['new_own_gib']:<9.2f} {med['old_peak_gib']:13.2f} > {med['new_peak_gib']:<9.2f}"
        )
    write_json(
        args.out,
        {
            "rev": args.rev,
            "images": args.images,
            "rounds": args.rounds,
            "steps": args.steps,
            "budget": not args.no_budget,
            "rows": rows,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
