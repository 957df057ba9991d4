"""``paint-rl train OVERRIDES...``: the Hydra training app (``python train.py`` is a thin shell over it).

The configs ship inside the package (``paint_rl/conf``), so an installed wheel trains as a checkout
does: ``paint-rl train algo=ppo_ssl seed=1``, ``paint-rl train -m algo=ppo,ssl``, ``--cfg job``.
Runs land in ``outputs/`` of the working directory.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from paint_rl.train.config import register_configs

__all__ = ["hydra_main", "train_app"]


@hydra.main(version_base="1.3", config_path="pkg://paint_rl.conf", config_name="config")
def train_app(cfg: DictConfig) -> float | None:
    """One training run: :func:`paint_rl.train.run.run`; returns Benchmark 2's score for sweepers."""
    from paint_rl.train.run import run

    metrics = run(cfg)
    return metrics.get("eval/benchmark2/score")


def hydra_main(overrides: list[str] | None = None, prog: str = "paint-rl train") -> int:
    """Run the Hydra app on ``overrides`` (``None``: this process's arguments)."""
    register_configs()
    if overrides is not None:
        sys.argv = [prog, *overrides]
    train_app()
    return 0


def add_arguments(parser) -> None:  # the argument list belongs to Hydra (``paint-rl train --help``)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. algo=ppo_ssl seed=1")


def run(args) -> int:
    return hydra_main(list(args.overrides))
