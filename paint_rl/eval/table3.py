"""``paint-rl table3``: the paper's Table 3, runtime painting of 400 x 400 patches.

``N`` seeded square crops (default 1000 of 400 x 400) are cut from the reference images, spread
evenly over them, and painted from a blank canvas by each agent (default: the bundled policy, the
greedy search painter and a random policy) with the same stroke budget (default 1000), the same
:class:`~paint_rl.painter.painter.PainterConfig`, the same medium and the same window-sampler seed. Per agent
the table gives mean ± standard deviation over patches of the L2 on 0-255 (per-pixel MSE), the
cumulative reward ``100 (L0 - LT) / L0``, PSNR, SSIM, and seconds per patch, with the paper's rows
beside.

Patches: image ``i`` gets an even share of ``N``; each patch is a crop at a uniformly drawn
position (``numpy.random.default_rng(seed)``). An image whose short side is under the patch size
is upscaled (bicubic, aspect kept) so that its short side equals the patch size, with a logged
note; ``--small skip`` drops such images instead. Images are loaded one at a time, so memory holds
one image and its painted patches, never the whole set.

The paper's L2 scale is not stated (docs/design.md, section 5: 1485 cannot be a per-pixel MSE on 0-255
together with 98% cumulative reward), so compare with the paper through the cumulative reward.
"""

from __future__ import annotations

import logging
import math
import statistics
from pathlib import Path

import numpy as np
import torch

from paint_rl.envs.data import ImageSource
from paint_rl.envs.data import cut_patches as cut_image
from paint_rl.eval.tables import cell, spread
from paint_rl.render.images import grid_sheet

log = logging.getLogger(__name__)

__all__ = ["PAPER_TABLE3", "by_image", "cut_patches", "summarise", "table3_markdown"]

#: The paper's Table 3: 1000 patches of 400 x 400, 1000 strokes (L2 of unstated scale, cumulative reward %).
PAPER_TABLE3 = {
    "LPaintB": {"l2": 1485.0, "cumulative_reward": 98.25},
    "PaintBot": {"l2": 1920.0, "cumulative_reward": 97.74},
}
METRICS = ("l2_255", "cumulative_reward", "psnr", "ssim", "seconds")
LABELS = {
    "policy": "policy (this repo)",
    "greedy": "greedy search",
    "random": "random policy",
    "greedy-window": "greedy search in windows",
}


def label(agent: str, polish: int | tuple[int, int] = 0) -> str:
    """The row label of ``agent``, with the polish steps its paintings got (a number, or the
    fewest and most when they varied)."""
    base = LABELS.get(agent, agent)
    lo, hi = polish if isinstance(polish, tuple) else (polish, polish)
    if not hi:
        return base
    return f"{base} + polish ({hi} steps)" if lo == hi else f"{base} + polish ({lo} to {hi} steps)"


def _fit(image: np.ndarray, size: int, name: str, small: str) -> np.ndarray | None:
    """``image`` as is, upscaled so that its short side is ``size``, or ``None`` (skipped)."""
    h, w, _ = image.shape
    if min(h, w) >= size:
        return image
    if small == "skip":
        log.warning("%s: %d x %d is smaller than the %d px patch; skipped", name, w, h, size)
        return None
    from PIL import Image

    scale = size / min(h, w)
    new = (max(size, math.ceil(w * scale)), max(size, math.ceil(h * scale)))
    log.info("%s: %d x %d is smaller than the %d px patch; upscaled to %d x %d", name, w, h, size, *new)
    return np.asarray(Image.fromarray(image).resize(new, Image.Resampling.BICUBIC))


def cut_patches(source: ImageSource, n: int, size: int, seed: int, small: str = "upscale"):
    """Yield ``(index, image name, patch)``: ``n`` seeded ``size`` x ``size`` crops, ``(3, S, S)``
    float in [0, 1], spread evenly over the images (one image in memory at a time).

    Raises:
        ValueError: ``n`` or ``size`` below 1, an empty source, or (with ``small="skip"``) no
            image as large as the patch.
    """
    if n < 1 or size < 1:
        raise ValueError(f"--n and --size must be >= 1, got n={n}, size={size}")
    if len(source) == 0:
        raise ValueError("the image source is empty")
    rng = np.random.default_rng(seed)
    done = 0
    for i in range(len(source)):
        want = -(-(n - done) // (len(source) - i))  # an even share of what is still missing
        if want <= 0:
            break
        image = _fit(source.load(i), size, source.names[i], small)
        if image is None:
            continue
        for crop in cut_image(image, want, size, rng):
            yield (
                done,
                Path(source.names[i]).stem,
                torch.from_numpy(crop.copy()).permute(2, 0, 1).float() / 255.0,
            )
            done += 1
    if done == 0:
        raise ValueError(
            f"no image is at least {size} x {size} ({', '.join(source.names)}); use --small upscale"
        )
    if done < n:
        log.warning("only %d of %d patches: the images after the skipped ones took no extra share", done, n)


def summarise(rows: list[dict]) -> dict[str, dict[str, float]]:
    """Mean and sample standard deviation of each metric over patches."""
    return {key: spread([r[key] for r in rows]) for key in METRICS}


def by_image(rows: dict[str, list[dict]]) -> dict[str, dict[str, float]]:
    """Mean cumulative reward per image and agent: ``{image: {agent: mean}}`` in patch order."""
    out: dict[str, dict[str, float]] = {}
    for agent, agent_rows in rows.items():
        groups: dict[str, list[float]] = {}
        for r in agent_rows:
            groups.setdefault(r["image"], []).append(r["cumulative_reward"])
        for image, values in groups.items():
            out.setdefault(image, {})[agent] = statistics.fmean(values)
    return out


def by_image_markdown(table: dict[str, dict[str, float]]) -> str:
    """Mean cumulative reward (%) per image: one row per image, one column per agent."""
    agents = list(next(iter(table.values()))) if table else []
    lines = [
        "| image | " + " | ".join(LABELS.get(a, a) for a in agents) + " |",
        "| --- |" + " ---: |" * len(agents),
    ]
    for image, means in table.items():
        lines.append(f"| {image} | " + " | ".join(f"{means[a]:.2f}" for a in agents) + " |")
    return "\n".join(lines) + "\n"


def table3_markdown(
    summary: dict[str, dict], *, n: int, size: int, strokes: int, images: int, polish: dict | None = None
) -> str:
    """The Markdown table: one row per agent (mean ± std over patches), the paper's rows below;
    ``polish``: the joint refinement steps each agent's paintings got (named in its row)."""
    lines = [
        "| painter | L2 (MSE, 0-255) | cumulative reward (%) | PSNR (dB) | SSIM | s / patch |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, stats in summary.items():
        lines.append(
            f"| {label(name, (polish or {}).get(name, 0))} | {cell(stats['l2_255'], 1)} | {cell(stats['cumulative_reward'], 2)} | "
            f"{cell(stats['psnr'], 2)} | {cell(stats['ssim'], 3)} | {cell(stats['seconds'], 2)} |"
        )
    for name, paper in PAPER_TABLE3.items():
        lines.append(
            f"| paper: {name} | {paper['l2']:.0f} (scale not stated) | {paper['cumulative_reward']:.2f} | - | - | - |"
        )
    lines.append("")
    lines.append(
        f"{n} patches of {size} x {size} from {images} reference images, {strokes} strokes each from a "
        "blank canvas, mean ± sample standard deviation over patches. The paper's L2 scale is not "
        "stated (it cannot be a per-pixel MSE on 0-255 at 98% cumulative reward): compare through "
        "the cumulative reward."
    )
    return "\n".join(lines) + "\n"


def _grid(rows: list[list[torch.Tensor]], labels: list[str], tile: int, path: Path, colors: int = 0) -> Path:
    """A PNG: one row per patch, one column per image (target, then each agent's painting)."""
    from PIL import Image

    from paint_rl.render.files import write_atomic

    grid = grid_sheet(rows, labels, tile)
    if colors:  # a palette PNG is a few times smaller; the paintings have few colours anyway
        grid = grid.quantize(colors, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.FLOYDSTEINBERG)
    write_atomic(path, lambda fh: grid.save(fh, format="PNG", optimize=True))
    return path
