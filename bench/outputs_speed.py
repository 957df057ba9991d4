"""Output writing speed of ``paint-rl paint``: every output writer against main's before issue 13 item 3.

Paints the ``bench/paint_speed.py`` image (1000 x 800) once with the default painter
(:class:`paint_rl.painter.painter.Painter`, 20,000 strokes; ``--cache`` keeps the painting for the
next run), then times each output of the painter's folder with the current code and with main's
code at commit 56ef00b (read with ``git show``, so this needs a git checkout), alternately, best of
``--repeats``:

* ``png``: ``painting.png`` (the painter's ``_to_png``; unchanged, one writer);
* ``npz``, ``json``: the stroke list (:meth:`StrokeList.save`; unchanged);
* ``svg``: :func:`paint_rl.render.strokes.write_svg` (the same bytes);
* ``gif``: :func:`paint_rl.render.strokes.write_timelapse` (the same pictures, decoded);
* ``metrics``: the metrics with SSIM, each in a fresh process after the painter's own imports, so
  that the import of scikit-image (main's SSIM) is counted: main's ``image_metrics`` against the
  torch SSIM of :mod:`paint_rl.painter.metrics`.

Prints a table (seconds, wall and CPU) and writes JSON (``--out``), with the checks that the old
and new outputs agree (SVG bytes, GIF frames, SSIM values).

    PYTHONPATH=. python bench/outputs_speed.py [--strokes 20000] [--repeats 3] [--cache /tmp/painting.pt]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- main's writers (56ef00b)
#: the commit whose writers are the baseline (before issue 13 item 3)
BASE = "56ef00b"


def _module_at(rev: str, path: str, name: str):
    """``path`` (a module of this repo) as it was at ``rev``, imported under ``name`` (needs git
    and this checkout's history), so the baseline runs the old code itself, not a copy of it."""
    import importlib.util

    text = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:{path}"], capture_output=True, text=True, check=True
    ).stdout
    file = Path(tempfile.mkdtemp(prefix="outputs_speed_")) / f"{name}.py"
    file.write_text(text)
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


# main's metrics: l2 and PSNR as now, SSIM through scikit-image (imported on first use); the old
# module's source, run as it was (``{old_metrics}``: its path, filled in by main)
_OLD_METRICS = """
import importlib.util
spec = importlib.util.spec_from_file_location("old_metrics", {old_metrics!r})
old_metrics = importlib.util.module_from_spec(spec)
spec.loader.exec_module(old_metrics)
image_metrics = old_metrics.image_metrics
"""
_NEW_METRICS = "from paint_rl.painter.metrics import image_metrics\n"

# a fresh process with the painter's own imports done, then: define (import) the metrics, compute
_METRICS_RUN = """
import json, sys, time
import torch
torch.set_num_threads({threads})
import paint_rl.painter.painter  # what paint-rl paint has imported by the time it writes the metrics
pair = torch.load(sys.argv[1])
wall, cpu = time.perf_counter(), time.process_time()
{define}
m = image_metrics(pair["image"], pair["target"])
print(json.dumps({{"wall": time.perf_counter() - wall, "cpu": time.process_time() - cpu, "ssim": m["ssim"],
                  "skimage": "skimage" in sys.modules}}))
"""


def _metrics_once(pair_path: Path, define: str, threads: int) -> dict:
    code = _METRICS_RUN.format(threads=threads, define=define)
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    done = subprocess.run(
        [sys.executable, "-c", code, str(pair_path)], capture_output=True, text=True, env=env, check=False
    )
    if done.returncode != 0:
        sys.stderr.write(done.stderr)
        raise SystemExit("metrics subprocess failed")
    return json.loads(done.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- the bench
def _painting(args):
    """The painting (image, target, strokes, batches), from ``--cache`` when it is there."""
    from paint_rl.render.strokes import StrokeList

    if args.cache and Path(args.cache).exists():
        saved = torch.load(args.cache)
        strokes = StrokeList.load(saved["strokes_npz"])
        return saved["image"], saved["target"], strokes, saved["batches"], saved["paint_s"]
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from paint_speed import _image

    from paint_rl.painter.painter import Painter

    target = torch.from_numpy(_image(args.height, args.width)).permute(2, 0, 1).contiguous()
    start = time.perf_counter()
    result = Painter().paint(target, args.strokes)
    paint_s = time.perf_counter() - start
    if args.cache:
        npz = Path(args.cache).with_suffix(".strokes.npz")
        result.strokes.save(npz)
        saved = {"image": result.image, "target": result.target, "batches": result.batches}
        torch.save({**saved, "strokes_npz": str(npz), "paint_s": paint_s}, args.cache)
    return result.image, result.target, result.strokes, result.batches, paint_s


def _best(write, repeats: int) -> tuple[float, float]:
    wall = cpu = math.inf
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        write()
        wall, cpu = min(wall, time.perf_counter() - w), min(cpu, time.process_time() - c)
    return wall, cpu


def _gif_frames(path) -> list[np.ndarray]:
    from PIL import Image

    with Image.open(path) as gif:
        out = []
        for i in range(gif.n_frames):
            gif.seek(i)
            out.append(np.asarray(gif.convert("RGB"), dtype=np.int16))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strokes", type=int, default=20_000)
    parser.add_argument("--height", type=int, default=800)
    parser.add_argument("--width", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--cache", default=None, help="keep the painting here (a .pt file) and reuse it")
    parser.add_argument("--out", default=str(ROOT / "outputs/bench/outputs_speed.json"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from paint_rl.painter.painter import _to_png
    from paint_rl.render.strokes import write_svg, write_timelapse

    image, target, strokes, batches, paint_s = _painting(args)
    base = _module_at(BASE, "paint_rl/render/strokes.py", "old_strokes")
    old_metrics_file = Path(_module_at(BASE, "paint_rl/painter/metrics.py", "old_metrics").__file__)
    print(f"painting: {len(strokes)} strokes, {args.width} x {args.height}, painted in {paint_s:.2f} s")
    rows: dict[str, dict] = {}
    checks: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        writers = {
            "png": (lambda: _to_png(image, tmp / "old.png"), None),
            "npz": (lambda: strokes.save(tmp / "old.npz"), None),
            "json": (lambda: strokes.save(tmp / "old.json"), None),
            "svg": (
                lambda: base.write_svg(strokes, tmp / "old.svg"),
                lambda: write_svg(strokes, tmp / "new.svg"),
            ),
            "gif": (
                lambda: base.write_timelapse(strokes, tmp / "old.gif", runs=batches),
                lambda: write_timelapse(strokes, tmp / "new.gif", runs=batches),
            ),
        }
        for name, (old, new) in writers.items():
            before = _best(old, args.repeats) if new is None else None
            if new is not None:  # alternate, so that both see the same machine
                before, after = (math.inf, math.inf), (math.inf, math.inf)
                for _ in range(args.repeats):
                    b, a = _best(old, 1), _best(new, 1)
                    before = (min(before[0], b[0]), min(before[1], b[1]))
                    after = (min(after[0], a[0]), min(after[1], a[1]))
            else:
                after = before
            rows[name] = {
                "old_wall": before[0],
                "old_cpu": before[1],
                "new_wall": after[0],
                "new_cpu": after[1],
            }
        checks["svg_same_bytes"] = (tmp / "old.svg").read_bytes() == (tmp / "new.svg").read_bytes()
        old_frames, new_frames = _gif_frames(tmp / "old.gif"), _gif_frames(tmp / "new.gif")
        checks["gif_frames"] = [len(old_frames), len(new_frames)]
        diffs = [float(np.abs(a - b).mean()) for a, b in zip(old_frames, new_frames, strict=True)]
        checks["gif_max_mean_abs_diff"] = max(diffs)
        checks["gif_last_mean_abs_diff"] = diffs[-1]
        checks["gif_bytes"] = [(tmp / "old.gif").stat().st_size, (tmp / "new.gif").stat().st_size]
        pair = tmp / "pair.pt"
        torch.save({"image": image, "target": target}, pair)
        before = after = None
        for _ in range(args.repeats):
            b = _metrics_once(pair, _OLD_METRICS.format(old_metrics=str(old_metrics_file)), args.threads)
            a = _metrics_once(pair, _NEW_METRICS, args.threads)
            before = b if before is None or b["wall"] < before["wall"] else before
            after = a if after is None or a["wall"] < after["wall"] else after
        rows["metrics"] = {
            "old_wall": before["wall"],
            "old_cpu": before["cpu"],
            "new_wall": after["wall"],
            "new_cpu": after["cpu"],
        }
        checks["ssim"] = [before["ssim"], after["ssim"]]
        checks["new_metrics_import_skimage"] = after["skimage"]
        # the painter's writer (the time-lapse in a thread beside the others) against the same
        # four writers one after the other, alternately
        from paint_rl.painter.painter import PaintResult, write_outputs

        result = PaintResult(image, target, strokes, 1.0, 0.0, 0.0, batches=batches)
        folder = {"n": 0}

        def together():
            folder["n"] += 1
            write_outputs(result, tmp / f"out{folder['n']}", metrics={})

        def in_turn():
            _to_png(image, tmp / "seq.png")
            strokes.save(tmp / "seq.npz")
            write_svg(strokes, tmp / "seq.svg")
            write_timelapse(strokes, tmp / "seq.gif", runs=batches)

        seq, par = (math.inf, math.inf), (math.inf, math.inf)
        for _ in range(args.repeats):
            a, b = _best(in_turn, 1), _best(together, 1)
            seq, par = (min(seq[0], a[0]), min(seq[1], a[1])), (min(par[0], b[0]), min(par[1], b[1]))
        overlap = {
            "in_turn_wall": seq[0],
            "in_turn_cpu": seq[1],
            "write_outputs_wall": par[0],
            "write_outputs_cpu": par[1],
        }
    total = {k: sum(r[k] for r in rows.values()) for k in ("old_wall", "old_cpu", "new_wall", "new_cpu")}
    painter_outputs = ("png", "npz", "svg", "gif", "metrics")  # what paint-rl paint writes
    rows["paint-rl outputs"] = {k: sum(rows[n][k] for n in painter_outputs) for k in total}

    print(
        f"\n{'output':18s} {'main wall':>10s} {'main CPU':>9s} {'new wall':>9s} {'new CPU':>8s} {'x (CPU)':>8s}"
    )
    for name, r in rows.items():
        speedup = r["old_cpu"] / r["new_cpu"] if r["new_cpu"] > 0 else math.inf
        print(
            f"{name:18s} {r['old_wall']:10.3f} {r['old_cpu']:9.3f} {r['new_wall']:9.3f} {r['new_cpu']:8.3f} "
            f"{speedup:7.1f}x"
        )
    print(f"\ntime-lapse / painting: {rows['gif']['new_wall'] / paint_s:.1%} (painting {paint_s:.2f} s)")
    print(
        f"png + npz + svg + gif one after the other: {overlap['in_turn_wall']:.3f} s; write_outputs "
        f"(the time-lapse in a thread beside them, + metrics.json): {overlap['write_outputs_wall']:.3f} s"
    )
    print("checks:", json.dumps(checks))
    report = {
        "outputs_together": overlap,
        "strokes": len(strokes),
        "height": args.height,
        "width": args.width,
        "threads": args.threads,
        "paint_s": paint_s,
        "seconds": rows,
        "checks": checks,
        "machine": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "cpu": platform.processor(),
        },
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
