"""Shared pieces of the Markdown reports: mean and spread of a list of numbers, and its table cell."""

from __future__ import annotations

import math
import statistics

__all__ = ["cell", "spread"]


def spread(values: list[float]) -> dict[str, float]:
    """``{"mean", "std"}`` of the finite ``values``: the sample standard deviation, NaN for fewer than two."""
    finite = [v for v in values if math.isfinite(v)]
    mean = statistics.fmean(finite) if finite else float("nan")
    std = statistics.stdev(finite) if len(finite) > 1 else float("nan")
    return {"mean": mean, "std": std}


def cell(stat: dict[str, float], digits: int = 2) -> str:
    """``"mean ± std"`` with ``digits`` decimals (the mean alone when the spread is undefined)."""
    if math.isnan(stat["std"]):
        return f"{stat['mean']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"
