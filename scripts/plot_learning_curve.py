"""Plot benchmark score against frames from a training run's CSV logs.

Usage::

    PYTHONPATH=. python scripts/plot_learning_curve.py RUN_DIR --out docs/img/ppo_learning_curve.png \
        [--random-b1 X --random-b2 Y]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_csv(path: Path) -> tuple[list[float], list[float]]:
    xs, ys = [], []
    for line in path.read_text().strip().splitlines():
        x, y = line.split(",")[:2]
        xs.append(float(x))
        ys.append(float(y))
    return xs, ys


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir")
    parser.add_argument("--out", required=True)
    parser.add_argument("--random-b1", type=float, default=None, help="random-policy Benchmark 1 score")
    parser.add_argument("--random-b2", type=float, default=None, help="random-policy Benchmark 2 score")
    parser.add_argument("--title", default="PPO (RL only): benchmark score during training")
    args = parser.parse_args()
    scalars = Path(args.run_dir) / "logs" / "scalars" / "eval"
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colours = {"benchmark1": "tab:blue", "benchmark2": "tab:orange"}
    labels = {"benchmark1": "Benchmark 1 (from another image)", "benchmark2": "Benchmark 2 (from blank)"}
    for bench, colour in colours.items():
        xs, ys = read_csv(scalars / bench / "score.csv")
        ax.plot(xs, ys, "-o", ms=3, color=colour, label=labels[bench])
    paper = {"benchmark1": 4.67, "benchmark2": 26.33}
    for bench, value in paper.items():
        ax.axhline(value, color=colours[bench], ls="--", lw=1, label=f"paper RL only, {bench[-1]}: {value}")
    for bench, value in (("benchmark1", args.random_b1), ("benchmark2", args.random_b2)):
        if value is not None:
            ax.axhline(
                value, color=colours[bench], ls=":", lw=1, label=f"random policy, {bench[-1]}: {value:.2f}"
            )
    ax.set_xlabel("env frames")
    ax.set_ylabel("average cumulative reward (%)")
    ax.set_title(args.title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
