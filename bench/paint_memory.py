"""Peak memory of ``paint-rl paint`` by image size: what fits on a machine, in one table.

Each size is the bundled sample (451 x 300) resized, bicubic, to about that many megapixels at 4:3,
written as a PNG into a temporary folder and painted by ``paint-rl paint`` in a fresh process
(``--threads 1 --workers 1 --no-progress --no-gif``, the agent's default config); the peak resident
memory is that process's own (its ``ru_maxrss``, as ``os.wait4`` reports it). One row per size and
stroke budget: the default 0 and 20,000 give the part that is not the painting (loading, the
outputs and their metrics) and ``paint-rl paint``'s default painting; at up to 2000 strokes the
search's painting is also polished, by default, and the polish has its own peak.

    PYTHONPATH=. python bench/paint_memory.py [--megapixels 1,4,12] [--strokes 0,20000] \
        [--agent greedy] [--out outputs/bench/paint_memory.json]

Prints a table (megapixels, strokes, peak GiB, seconds) and, for each budget, a least-squares line
through its rows (GiB = a + b x megapixels); writes JSON.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _report import write_json
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "paint_rl" / "assets" / "sample.jpg"


def parse_list(text: str, kind=float, least: float = 0.0, strict: bool = True) -> list:
    """Comma-separated numbers of ``kind``, each above ``least`` (``strict=False``: at least it)."""
    try:
        values = [kind(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if any(v <= least if strict else v < least for v in values):
        raise argparse.ArgumentTypeError(
            f"expected numbers {'>' if strict else '>='} {least:g}, got {text!r}"
        )
    return values


def parse_budgets(text: str) -> list[int]:
    return parse_list(text, int, 0, strict=False)


def image_of(megapixels: float, folder: Path) -> tuple[Path, int, int]:
    """The sample resized to about ``megapixels`` at 4:3, as a PNG in ``folder``."""
    w = round(math.sqrt(megapixels * 1e6 * 4 / 3))
    h = round(w * 3 / 4)
    path = folder / f"sample_{w}x{h}.png"
    with Image.open(SAMPLE) as img:
        img.convert("RGB").resize((w, h), Image.BICUBIC).save(path)
    return path, w, h


def peak_of(image: Path, strokes: int, agent: str, out: Path) -> tuple[float, float]:
    """Peak resident GiB (the process's own ``ru_maxrss``, from ``os.wait4``) and wall seconds of
    one ``paint-rl paint`` process."""
    cmd = [sys.executable, "-m", "paint_rl.cli", "paint", str(image), "--strokes", str(strokes)]
    cmd += ["--agent", agent, "--threads", "1", "--workers", "1", "--no-progress", "--no-gif"]
    cmd += ["--out", str(out), "--overwrite"]
    with tempfile.TemporaryFile("w+") as log:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            log.seek(0)
            raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{log.read()[-2000:]}")
    return usage.ru_maxrss / 2**20, seconds  # KiB on Linux


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--megapixels", type=parse_list, default=[1.0, 4.0, 12.0])
    parser.add_argument("--strokes", type=parse_budgets, default=[0, 20000], help="budgets (default 0,20000)")
    parser.add_argument("--agent", default="greedy", help="greedy (default), greedy-window, policy, random")
    parser.add_argument("--out", default="outputs/bench/paint_memory.json")
    args = parser.parse_args()
    if platform.system() != "Linux":
        raise SystemExit("ru_maxrss is read as KiB, as Linux reports it; run this on Linux")
    sizes = sorted(args.megapixels)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for strokes in args.strokes:
            for mp in sizes:
                image, w, h = image_of(mp, folder)
                gib, seconds = peak_of(image, strokes, args.agent, folder / "out")
                rows.append(
                    dict(megapixels=w * h / 1e6, width=w, height=h, strokes=strokes, gib=gib, seconds=seconds)
                )
                print(f"{w} x {h}, {strokes} strokes: {gib:.2f} GiB in {seconds:.1f} s", flush=True)
    print(f"\n{'megapixels':>10s} {'size':>12s} {'strokes':>7s} | {'peak GiB':>8s} {'seconds':>7s}")
    for r in rows:
        print(
            f"{r['megapixels']:10.2f} {r['width']:>5d} x {r['height']:<5d} {r['strokes']:7d} | "
            f"{r['gib']:8.2f} {r['seconds']:7.1f}"
        )
    fits = {}
    for strokes in args.strokes:
        mine = [r for r in rows if r["strokes"] == strokes]
        if len(mine) > 1:
            slope, base = np.polyfit([r["megapixels"] for r in mine], [r["gib"] for r in mine], 1)
            fits[str(strokes)] = {"gib_base": float(base), "gib_per_megapixel": float(slope)}
            print(f"{strokes} strokes: about {base:.2f} GiB + {slope:.3f} GiB a megapixel")
    write_json(args.out, {"agent": args.agent, "strokes": args.strokes, "rows": rows, "fits": fits})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
