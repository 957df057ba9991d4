"""``paint-rl table2``: the paper's Table 2 (and Fig. 3) from a sweep of training runs.

Every run folder under the given folders (a folder holding ``checkpoints/last.pt``) is scored on
the same fixed benchmark sets (docs/design.md, section 5: held-out 41 x 41 patches, critic condition on,
deterministic policy, 50 strokes, scores at 10 and 20 strokes too); the random policy and the
greedy search painter are scored on the same sets in the same run. Runs are grouped by scheme
(``algo.name``): mean and spread (sample standard deviation) over seeds.
"""

from __future__ import annotations

import logging
import statistics
from pathlib import Path

from paint_rl.eval.tables import cell, spread

log = logging.getLogger(__name__)

__all__ = ["PAPER_TABLE2", "find_runs", "table2_markdown"]

#: The paper's Table 2 (average cumulative reward, %).
PAPER_TABLE2 = {"ppo": (4.67, 26.33), "ssl": (31.20, 30.79), "ppo_ssl": (49.42, 61.13)}
LABELS = {
    "ppo": "RL only (PPO)",
    "ssl": "SSL only",
    "ppo_ssl": "Combined (SSL + PPO)",
    "bc": "BC (expert pairs)",
}
SCHEME_ORDER = ("ppo", "ssl", "ppo_ssl", "bc")


def find_runs(folders: list[str | Path]) -> list[Path]:
    """Run folders (holding ``checkpoints/last.pt``) under ``folders``, sorted."""
    runs = set()
    for folder in folders:
        folder = Path(folder)
        if not folder.exists():
            raise ValueError(f"{folder}: no such folder")
        runs.update(p.parent.parent for p in folder.rglob("checkpoints/last.pt"))
    if not runs:
        raise ValueError(f"no training run (checkpoints/last.pt) under {', '.join(map(str, folders))}")
    return sorted(runs)


def _cell(values: list[float]) -> str:
    return cell(spread(values))


def table2_markdown(rows: list[dict], baselines: dict[str, dict], n: int) -> str:
    """The Markdown table: schemes (mean ± std over seeds), baselines, and the paper's numbers."""
    lines = [
        "| scheme | seeds | Benchmark 1 | Benchmark 2 | B1 @10 / @20 | B2 @10 / @20 | frames | minutes | paper B1 | paper B2 |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for scheme in [s for s in SCHEME_ORDER if any(r["scheme"] == s for r in rows)]:
        group = [r for r in rows if r["scheme"] == scheme]
        get = lambda key, g=group: [r["scores"][key] for r in g]  # noqa: E731
        paper = PAPER_TABLE2.get(scheme, ("", ""))
        frames = statistics.fmean(r["frames"] for r in group)
        minutes = statistics.fmean(r["minutes"] for r in group)
        lines.append(
            f"| {LABELS.get(scheme, scheme)} | {len(group)} | {_cell(get('benchmark1/score'))} | "
            f"{_cell(get('benchmark2/score'))} | "
            f"{_cell(get('benchmark1/score@10'))} / {_cell(get('benchmark1/score@20'))} | "
            f"{_cell(get('benchmark2/score@10'))} / {_cell(get('benchmark2/score@20'))} | "
            f"{frames:,.0f} | {minutes:.1f} | {paper[0]} | {paper[1]} |"
        )
    for name, scores in baselines.items():
        lines.append(
            f"| {name} (baseline) | - | {scores['benchmark1/score']:.2f} | {scores['benchmark2/score']:.2f} | "
            f"{scores['benchmark1/score@10']:.2f} / {scores['benchmark1/score@20']:.2f} | "
            f"{scores['benchmark2/score@10']:.2f} / {scores['benchmark2/score@20']:.2f} | - | - | | |"
        )
    lines.append("")
    lines.append(
        f"Average cumulative reward (%) on {n} held-out 41 x 41 patches per benchmark, critic condition "
        "on (t_min = 5), 50 strokes; mean ± sample standard deviation over seeds."
    )
    return "\n".join(lines) + "\n"


def plot_fig3(rows: list[dict], path: Path) -> Path:
    """The paper's Fig. 3: benchmark scores during training, PPO from scratch against PPO after SSL."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    colours = {"ppo": "tab:blue", "ppo_ssl": "tab:red", "ssl": "tab:green"}
    for ax, bench in zip(axes, ("benchmark1", "benchmark2"), strict=True):
        for r in rows:
            csv = r["run"] / "logs" / "scalars" / "eval" / bench / "score.csv"
            if r["scheme"] not in colours or not csv.exists():
                continue
            xs, ys = [], []
            for line in csv.read_text().strip().splitlines():
                x, y = line.split(",")[:2]
                xs.append(float(x))
                ys.append(float(y))
            ax.plot(
                xs,
                ys,
                "-o",
                ms=2.5,
                color=colours[r["scheme"]],
                alpha=0.8,
                label=f"{LABELS[r['scheme']]}, seed {r['seed']}",
            )
        ax.set_title(
            f"Benchmark {bench[-1]} ({'from another image' if bench.endswith('1') else 'from blank'})"
        )
        ax.set_xlabel("env frames")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("average cumulative reward (%)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
