"""Output writing speed of ``paint-rl paint``: every output writer against main's before issue 13 item 3.

Paints the ``bench/paint_speed.py`` image (1000 x 800) once with the default painter
(:class:`paint_rl.painter.painter.Painter`, 20,000 strokes; ``--cache`` keeps the painting for the
next run), then times each output of the painter's folder with the current code and with a copy
of main's code kept below (``_old_*``, from commit 56ef00b), alternately, best of ``--repeats``:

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
def _old_write_svg(strokes, path, *, background: str = "#ffffff"):
    from xml.sax.saxutils import quoteattr

    path = Path(path)
    h, w = strokes.height, strokes.width_px
    p0 = strokes.p0.detach().cpu().double().numpy() + 0.5
    p1 = strokes.p1.detach().cpu().double().numpy() + 0.5
    widths = strokes.width.detach().cpu().double().numpy()
    rgb = np.round(strokes.color.detach().cpu().double().clamp(0, 1).numpy() * 255).astype(int)
    alpha = strokes.alpha.detach().cpu().double().numpy()
    with path.open("w", encoding="utf-8") as f:
        f.write('<?xml version="1.0" encoding="UTF-8"?>\n')
        f.write(
            f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}" height="{h}" '
            f'viewBox="0 0 {w} {h}">\n'
        )
        f.write(f'<rect x="0" y="0" width="{w}" height="{h}" fill={quoteattr(background)}/>\n')
        f.write('<g fill="none" stroke-linecap="round">\n')
        for i in range(len(strokes)):
            r, g, b = rgb[i]
            f.write(
                f'<line x1="{p0[i, 1]:.3f}" y1="{p0[i, 0]:.3f}" x2="{p1[i, 1]:.3f}" y2="{p1[i, 0]:.3f}" '
                f'stroke="#{r:02x}{g:02x}{b:02x}" stroke-width="{widths[i]:.3f}" '
                f'stroke-opacity="{alpha[i]:.4f}"/>\n'
            )
        f.write("</g>\n</svg>\n")
    return path


def _old_write_timelapse(strokes, path, *, frames=60, max_side=320, duration_ms=80, final_hold=10, runs=None):
    path = Path(path)
    images = list(_old_replay_frames(strokes, frames, max_side, runs))
    palette = _old_palette(images[-1], 255)
    lut = _old_palette_lut(palette)
    pictures = [_old_indexed(frame, lut, palette) for frame in images]
    durations = [duration_ms] * len(pictures)
    durations[-1] = duration_ms * (1 + max(0, final_hold))
    pictures[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=pictures[1:],
        duration=durations,
        loop=0,
        optimize=False,
    )
    return path


def _old_scaled(strokes, sl, scale):
    p0, p1, width = strokes.p0[sl], strokes.p1[sl], strokes.width[sl]
    if scale != 1.0:
        p0 = (p0 + 0.5) * scale - 0.5
        p1 = (p1 + 0.5) * scale - 0.5
        width = width * scale
    return p0, p1, width


def _old_replay_frames(strokes, frames, max_side, runs=None):
    from paint_rl.render.images import to_hwc8
    from paint_rl.render.media import make_medium

    n = len(strokes)
    scale = min(1.0, max_side / max(strokes.height, strokes.width_px))
    size = (max(1, round(strokes.height * scale)), max(1, round(strokes.width_px * scale)))
    medium = make_medium(strokes.brush, *size)
    every = max(1, -(-n // max(1, frames)))
    yield to_hwc8(medium.image())
    if n == 0:
        return
    p0, p1, width = _old_scaled(strokes, slice(None), scale)
    brush = medium.brush
    cuts = _old_disjoint_runs(p0, p1, width, brush, *size, hints=runs)
    canvas = medium.canvas
    for start in range(0, n, every):
        stop = min(n, start + every)
        bounds = [start, *(c for c in cuts if start < c < stop), stop]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            _old_draw_disjoint(
                canvas, p0[a:b], p1[a:b], width[a:b], strokes.color[a:b], strokes.alpha[a:b], brush
            )
        yield to_hwc8(canvas)


def _old_draw_disjoint(canvas, p0, p1, width, color, alpha, brush):
    from paint_rl.render.geometry import stroke_box

    _, h, w = canvas.shape
    boxes = stroke_box(p0, p1, width, h, w, brush.margin(width))
    ext = (boxes[:, 2:] - boxes[:, :2]).amax(0).clamp_min(1)
    bh, bw = min(h, int(ext[0])), min(w, int(ext[1]))
    origin = torch.minimum(boxes[:, :2], torch.tensor([h - bh, w - bw]))
    rows = (origin[:, :1] + torch.arange(bh))[:, :, None]
    cols = (origin[:, 1:] + torch.arange(bw))[:, None, :]
    index = (rows * w + cols).reshape(-1)
    flat = canvas.view(3, -1)
    crops = flat.index_select(1, index).view(3, -1, bh, bw).transpose(0, 1)
    coverage = brush.coverage(p0, p1, width, rows.to(canvas.dtype), cols.to(canvas.dtype))
    out = brush.composite(crops, coverage, color, alpha)
    mask = (coverage > 0).reshape(-1)
    flat.index_copy_(1, index[mask], out.transpose(0, 1).reshape(3, -1)[:, mask])


def _old_disjoint_runs(p0, p1, width, brush, h, w, hints=None):
    from paint_rl.render.geometry import stroke_box

    boxes = stroke_box(p0, p1, width, h, w, brush.margin(width))
    n = boxes.shape[0]
    starts = sorted({0, *(int(i) for i in hints if 0 < i < n)}) if hints is not None else range(0, n, 256)
    ends = [*list(starts)[1:], n]
    cuts = []
    for a, b in zip(starts, ends, strict=True):
        if a > 0:
            cuts.append(a)
        while b - a > 1:
            r0, c0, r1, c1 = boxes[a:b].unbind(1)
            hit = (r0[:, None] < r1[None]) & (r0[None] < r1[:, None]) & (c0[:, None] < c1[None])
            hit &= c0[None] < c1[:, None]
            hit = torch.tril(hit, diagonal=-1).any(1)
            if not bool(hit.any()):
                break
            a += int(hit.nonzero()[0, 0])
            cuts.append(a)
    return cuts


def _old_palette(frame, colors):
    from PIL import Image

    colors = max(2, min(256, colors))
    step = max(1, int((frame.shape[0] * frame.shape[1] / 40_000) ** 0.5))
    sample = np.ascontiguousarray(frame[::step, ::step])
    quant = Image.fromarray(sample, "RGB").quantize(colors=colors - 1, method=Image.Quantize.FASTOCTREE)
    used = len(quant.getcolors(256) or []) or colors - 1
    pal = np.asarray(quant.getpalette()[: 3 * used], dtype=np.uint8).reshape(-1, 3)
    return np.concatenate([pal, np.full((1, 3), 255, np.uint8)])


def _old_palette_lut(palette, bits=5):
    levels = 1 << bits
    centres = (torch.arange(levels, dtype=torch.float32) + 0.5) * (256 / levels)
    grid = torch.stack(torch.meshgrid(centres, centres, centres, indexing="ij"), -1).reshape(-1, 3)
    pal = torch.from_numpy(palette).float()
    return torch.cdist(grid, pal).argmin(1).to(torch.uint8).numpy()


def _old_indexed(frame, lut, palette):
    from PIL import Image

    q = (frame >> 3).astype(np.intp)
    key = (q[..., 0] << 10) | (q[..., 1] << 5) | q[..., 2]
    image = Image.fromarray(lut[key], "P")
    image.putpalette(palette.reshape(-1).tolist())
    return image


# main's metrics: l2 and PSNR as now, SSIM through scikit-image (imported on first use)
_OLD_METRICS = """
from paint_rl.envs.sim import l2_loss
from paint_rl.painter.metrics import psnr
def image_metrics(a, b):
    from skimage.metrics import structural_similarity
    mse = float(l2_loss(a[None], b[None]))
    x, y = a.permute(1, 2, 0).numpy(), b.permute(1, 2, 0).numpy()
    s = float(structural_similarity(x, y, channel_axis=2, data_range=1.0, win_size=7))
    return {"l2": mse, "l2_255": mse * 255.0**2, "psnr": psnr(mse), "ssim": s}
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
                lambda: _old_write_svg(strokes, tmp / "old.svg"),
                lambda: write_svg(strokes, tmp / "new.svg"),
            ),
            "gif": (
                lambda: _old_write_timelapse(strokes, tmp / "old.gif", runs=batches),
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
            b = _metrics_once(pair, _OLD_METRICS, args.threads)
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
    print("checks:", json.dumps(checks))
    report = {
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
