"""Time-lapse writing speed: the GIF writer against the one of commit 2ed9d99 (before issue 13).

Paints the ``bench/paint_speed.py`` image (1000 x 800, 20,000 strokes, the default greedy
search), then writes the time-lapse of its stroke list with both writers, alternately, and
prints the best of ``--repeats`` wall and CPU times of each.

    PYTHONPATH=. python bench/timelapse_speed.py --old /tmp/old_strokes.py   # git show 2ed9d99:paint_rl/render/strokes.py
"""

from __future__ import annotations

import argparse
import importlib.util
import tempfile
import time
from pathlib import Path

import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", required=True, help="a copy of the old paint_rl/render/strokes.py")
    parser.add_argument("--strokes", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from paint_speed import _image

    from paint_rl.painter.painter import Painter
    from paint_rl.render.strokes import write_timelapse

    spec = importlib.util.spec_from_file_location("old_strokes", args.old)
    old = importlib.util.module_from_spec(spec)
    sys.modules["old_strokes"] = old
    spec.loader.exec_module(old)
    target = torch.from_numpy(_image(800, 1000)).permute(2, 0, 1).contiguous()
    result = Painter().paint(target, args.strokes)
    best = {"new": [1e9, 1e9], "old": [1e9, 1e9]}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for name, write in (
                ("new", lambda: write_timelapse(result.strokes, Path(tmp) / "new.gif", runs=result.batches)),
                ("old", lambda: old.write_timelapse(result.strokes, Path(tmp) / "old.gif")),
            ):
                wall, cpu = time.perf_counter(), time.process_time()
                write()
                best[name] = [
                    min(best[name][0], time.perf_counter() - wall),
                    min(best[name][1], time.process_time() - cpu),
                ]
        sizes = {n: (Path(tmp) / f"{n}.gif").stat().st_size for n in best}
    for name, (wall, cpu) in best.items():
        print(f"{name}: {wall:.2f} s wall, {cpu:.2f} s CPU, {sizes[name] / 1e6:.1f} MB")
    print(f"old / new (CPU): {best['old'][1] / best['new'][1]:.1f}x")


if __name__ == "__main__":
    main()
