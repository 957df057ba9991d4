"""``paint-rl demo``: random strokes on built-in reference patches, and pictures of what the agent sees.

Writes two PNG files to ``--out``:

* ``canvas_vs_target.png``: for a few episodes, the target patch, the start canvas and the canvas
  after ``--strokes`` random strokes (with the fraction of the loss removed);
* ``observation_views.png``: the four views of ``Obs(s, s*)`` for one of them (egocentric crops of
  canvas and target centred on the brush, global views of both), and the paper's tiled layout.

The same code makes the pictures of ``docs/env.md`` (``paint-rl demo --out docs/img/env``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from torchrl.envs.utils import step_mdp

from paint_rl.envs.observation import stacked_to_tiled
from paint_rl.envs.painting_env import make_env

log = logging.getLogger(__name__)

__all__ = ["paint_random", "save_figures"]


def paint_random(episodes: int = 4, strokes: int = 20, seed: int = 0, start: str = "blank"):
    """Run ``strokes`` random strokes on ``episodes`` canvases; returns ``(first, last)`` tensordicts."""
    if strokes < 1 or episodes < 1:
        raise ValueError(f"--strokes and --episodes must be >= 1, got {strokes} and {episodes}")
    env = make_env(episodes, start=start, max_steps=strokes, seed=seed)
    g = torch.Generator().manual_seed(seed)
    td = env.reset()
    first = td.clone()
    for _ in range(strokes):
        td["action"] = torch.rand(episodes, 6, generator=g)
        td = step_mdp(env.step(td))
    return first, td


def _image(t: torch.Tensor) -> np.ndarray:
    return t.permute(1, 2, 0).clamp(0, 1).cpu().numpy()


def _frame(ax) -> None:
    # Axes without ticks but with their frame: a white canvas stays visible on a white page.
    ax.set_xticks([])
    ax.set_yticks([])


def save_figures(first, last, out: Path) -> list[Path]:
    """Write the two demo pictures for the episodes in ``first`` / ``last``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from paint_rl.render.files import write_atomic

    out.mkdir(parents=True, exist_ok=True)
    n = last.batch_size[0]
    strokes = int(last["step_count"][0])
    removed = (1.0 - last["loss"] / last["initial_loss"].clamp_min(1e-12))[:, 0].tolist()

    fig, axes = plt.subplots(n, 3, figsize=(4.8, 1.7 * n), squeeze=False)
    for i in range(n):
        views = [
            (first["target"][i], "target"),
            (first["canvas"][i], "start"),
            (last["canvas"][i], f"after {strokes} random strokes\nsum of rewards {100 * removed[i]:+.0f}%"),
        ]
        for ax, (img, title) in zip(axes[i], views, strict=True):
            ax.imshow(_image(img), interpolation="nearest")
            ax.set_title(title, fontsize=7)
            _frame(ax)
    fig.tight_layout()
    canvas_path = out / "canvas_vs_target.png"
    write_atomic(canvas_path, lambda fh, fig=fig: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)

    obs = last["observation"][0]
    pos = last["position"][0].tolist()
    fig, axes = plt.subplots(1, 5, figsize=(9.0, 2.2), gridspec_kw={"width_ratios": [1, 1, 1, 1, 2]})
    titles = [
        "canvas crop\n(at the brush)",
        "target crop\n(at the brush)",
        "canvas, global",
        "target, global",
    ]
    for k, (ax, title) in enumerate(zip(axes[:4], titles, strict=True)):
        ax.imshow(_image(obs[3 * k : 3 * k + 3]), interpolation="nearest")
        ax.set_title(title, fontsize=8)
        _frame(ax)
    axes[0].plot([20], [20], "r+", markersize=8)  # the brush is the crop's centre pixel
    axes[2].plot([pos[1]], [pos[0]], "r+", markersize=8)
    axes[4].imshow(_image(stacked_to_tiled(obs[None])[0]), interpolation="nearest")
    axes[4].set_title('tiled layout (3 x 82 x 82)\n= the same 12 x 41 x 41 "stacked" pixels', fontsize=8)
    _frame(axes[4])
    fig.tight_layout()
    views_path = out / "observation_views.png"
    write_atomic(views_path, lambda fh, fig=fig: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)
    return [canvas_path, views_path]
