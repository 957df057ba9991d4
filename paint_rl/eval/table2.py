"""``paint-rl table2``: the paper's Table 2 (and Fig. 3) from a sweep of training runs.

Every run folder under the given folders (a folder holding ``checkpoints/last.pt``) is scored on
the same fixed benchmark sets (docs/design.md, section 5: held-out 41 x 41 patches, critic condition on,
deterministic policy, 50 strokes, scores at 10 and 20 strokes too); the random policy and the
greedy search painter are scored on the same sets in the same run. Runs are grouped by scheme
(:func:`scheme_of`: ``algo.name``, whether a search run started with SSL rounds, and the actor
family ``model.name``): mean and spread (sample standard deviation) over seeds. With learned search
(``--proposals 1,8``) every run is also scored as the best of ``K`` proposals per step.
"""

from __future__ import annotations

import logging
import statistics
from pathlib import Path

from paint_rl.eval.tables import cell, spread

log = logging.getLogger(__name__)

__all__ = ["PAPER_TABLE2", "find_runs", "label_of", "scheme_of", "table2_markdown"]

#: The paper's Table 2 (average cumulative reward, %).
PAPER_TABLE2 = {"ppo": (4.67, 26.33), "ssl": (31.20, 30.79), "ppo_ssl": (49.42, 61.13)}
LABELS = {
    "ppo": "RL only (PPO)",
    "ssl": "SSL only",
    "ppo_ssl": "Combined (SSL + PPO)",
    "bc": "BC (expert pairs)",
    "search": "Search-improved cloning",
    "ssl_search": "Search-improved cloning after one SSL round",
}
SCHEME_ORDER = ("ppo", "ssl", "ppo_ssl", "bc", "search", "ssl_search")
#: how an actor family other than the paper's Gaussian shows in a scheme's key and label
MODEL_LABELS = {"spatial": "spatial mixture actor"}


def scheme_of(cfg) -> str:
    """A run's row: ``algo.name`` (``ssl_search`` for a search run with ``algo.ssl_first > 0``),
    with ``/<model.name>`` appended for actors other than the paper's (``search/spatial``)."""
    name = str(cfg.algo.name)
    if name == "search" and int(cfg.algo.get("ssl_first", 0) or 0) > 0:
        name = "ssl_search"
    model = str(cfg.model.get("name", "cnn"))
    return name if model == "cnn" else f"{name}/{model}"


def label_of(scheme: str) -> str:
    """The table's name of a :func:`scheme_of` key."""
    name, _, model = scheme.partition("/")
    label = LABELS.get(name, name)
    return f"{label}, {MODEL_LABELS.get(model, model)}" if model else label


def _order(scheme: str) -> tuple[int, str]:
    name, _, model = scheme.partition("/")
    return (SCHEME_ORDER.index(name) if name in SCHEME_ORDER else len(SCHEME_ORDER), model)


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


def table2_markdown(
    rows: list[dict], baselines: dict[str, dict], n: int, proposals: tuple[int, ...] = ()
) -> str:
    """The Markdown table: schemes (mean ± std over seeds), baselines, and the paper's numbers.

    ``proposals``: the ``K > 1`` each run was also scored at (``row["by_k"][str(K)]``), one column
    pair per ``K``."""
    extra = [k for k in proposals if k > 1]
    head = "".join(f" K={k}: B1 | K={k}: B2 |" for k in extra)
    lines = [
        "| scheme | seeds | Benchmark 1 | Benchmark 2 | B1 @10 / @20 | B2 @10 / @20 |"
        + head
        + " frames | minutes | paper B1 | paper B2 |",
        "| --- | ---: | ---: | ---: | ---: | ---: |"
        + " ---: | ---: |" * len(extra)
        + " ---: | ---: | ---: | ---: |",
    ]
    for scheme in sorted({r["scheme"] for r in rows}, key=_order):
        group = [r for r in rows if r["scheme"] == scheme]
        get = lambda key, g=group: [r["scores"][key] for r in g]  # noqa: E731
        paper = PAPER_TABLE2.get(scheme, ("", ""))
        frames = statistics.fmean(r["frames"] for r in group)
        minutes = statistics.fmean(r["minutes"] for r in group)
        searched = "".join(
            f" {_cell([r['by_k'][str(k)]['benchmark1/score'] for r in group])} |"
            f" {_cell([r['by_k'][str(k)]['benchmark2/score'] for r in group])} |"
            for k in extra
        )
        lines.append(
            f"| {label_of(scheme)} | {len(group)} | {_cell(get('benchmark1/score'))} | "
            f"{_cell(get('benchmark2/score'))} | "
            f"{_cell(get('benchmark1/score@10'))} / {_cell(get('benchmark1/score@20'))} | "
            f"{_cell(get('benchmark2/score@10'))} / {_cell(get('benchmark2/score@20'))} |{searched} "
            f"{frames:,.0f} | {minutes:.1f} | {paper[0]} | {paper[1]} |"
        )
    for name, scores in baselines.items():
        lines.append(
            f"| {name} (baseline) | - | {scores['benchmark1/score']:.2f} | {scores['benchmark2/score']:.2f} | "
            f"{scores['benchmark1/score@10']:.2f} / {scores['benchmark1/score@20']:.2f} | "
            f"{scores['benchmark2/score@10']:.2f} / {scores['benchmark2/score@20']:.2f} |"
            + " |" * (2 * len(extra))
            + " - | - | | |"
        )
    lines.append("")
    searched = (
        f" K={', '.join(map(str, extra))}: learned search, the best of K policy proposals per stroke (the mean among them), scored exactly."
        if extra
        else ""
    )
    lines.append(
        f"Average cumulative reward (%) on {n} held-out 41 x 41 patches per benchmark, critic condition "
        "on (t_min = 5), 50 strokes; the deterministic policy (K = 1) unless a column says K; "
        f"mean ± sample standard deviation over seeds.{searched}"
    )
    return "\n".join(lines) + "\n"


def plot_fig3(rows: list[dict], path: Path) -> Path:
    """The paper's Fig. 3: benchmark scores during training, one colour per scheme, a line per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    palette = (
        "tab:blue",
        "tab:green",
        "tab:red",
        "tab:gray",
        "tab:purple",
        "tab:orange",
        "tab:brown",
        "tab:pink",
    )
    schemes = sorted({r["scheme"] for r in rows}, key=_order)
    colours = {scheme: palette[i % len(palette)] for i, scheme in enumerate(schemes)}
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
                label=f"{label_of(r['scheme'])}, seed {r['seed']}",
            )
        ax.set_title(
            f"Benchmark {bench[-1]} ({'from another image' if bench.endswith('1') else 'from blank'})"
        )
        ax.set_xlabel("env frames")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("average cumulative reward (%)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    from paint_rl.render.files import write_atomic

    # whole or not at all, in the format the name says (.png, .pdf, .svg, ...)
    write_atomic(path, lambda fh: fig.savefig(fh, format=path.suffix.lstrip(".").lower() or "png", dpi=110))
    plt.close(fig)
    return path
