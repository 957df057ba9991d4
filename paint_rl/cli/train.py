"""``paint-rl train OVERRIDES...``: the Hydra training app (``python train.py`` is a thin shell over it).

The configs ship inside the package (``paint_rl/conf``), so an installed wheel trains as a checkout
does: ``paint-rl train algo=ppo_ssl seed=1``, ``paint-rl train -m algo=ppo,ssl``, ``--cfg job``.
Runs land in ``outputs/`` of the working directory.
"""

from __future__ import annotations

import logging
import shutil
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from paint_rl.train.config import register_configs

__all__ = ["hydra_main", "train_app"]


@hydra.main(version_base="1.3", config_path="pkg://paint_rl.conf", config_name="config")
def train_app(cfg: DictConfig) -> float | None:
    """One training run: :func:`paint_rl.train.run.run`; returns Benchmark 2's score for sweepers.

    A bad value (``ValueError``) or file (``OSError``) ends the process with a one-line message and
    exit status 2, Ctrl-C with status 130; a run folder that Hydra made for a run that never
    started (only ``.hydra/`` and the log in it) is removed.
    """
    from paint_rl.cli.allocator import tune_allocator
    from paint_rl.train.run import run

    # in the job itself: a sweep's launcher (joblib) runs each job in a process of its own
    tune_allocator()  # freed batch tensors stay in the heap (paint_rl.cli.allocator)
    log = logging.getLogger("paint_rl")
    try:
        metrics = run(cfg)
    except (ValueError, OSError) as exc:
        log.error("%s", exc)
        _remove_unstarted_run_dir()
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        log.error("interrupted")
        raise SystemExit(130) from None
    return metrics.get("eval/benchmark2/score")


def _remove_unstarted_run_dir() -> None:
    """Remove Hydra's run folder when it holds nothing but Hydra's own files (``.hydra/``, ``*.log``)."""
    from hydra.core.hydra_config import HydraConfig

    try:
        folder = Path(HydraConfig.get().runtime.output_dir).resolve()
    except Exception:  # not under Hydra (a direct call): nothing was made for the run
        return
    if folder == Path.cwd().resolve() or not folder.is_dir():
        return
    entries = list(folder.iterdir())
    if all(p.name == ".hydra" or (p.is_file() and p.suffix == ".log") for p in entries):
        shutil.rmtree(folder, ignore_errors=True)
        cwd = Path.cwd().resolve()
        for parent in folder.parents:  # and the empty folders Hydra made above it (outputs/ppo)
            if parent == cwd or cwd not in parent.parents:
                break
            try:
                parent.rmdir()
            except OSError:
                break


#: Hydra's own folder overrides, checked before Hydra makes them (it fails there with a traceback
#: hint and exit status 1)
RUN_DIR_KEYS = ("hydra.run.dir", "hydra.sweep.dir")


def check_run_dirs(overrides: list[str]) -> None:
    """Refuse, with one :class:`OSError` naming the override, a literal ``hydra.run.dir=`` or
    ``hydra.sweep.dir=`` where no folder can be made (a file in its place or above it, a
    read-only place). Values with interpolations (``${now:...}``) are left to Hydra."""
    from paint_rl.render.files import check_writable

    for arg in overrides:
        key, sep, value = arg.lstrip("+~").partition("=")
        if sep and key in RUN_DIR_KEYS and value and "${" not in value:
            check_writable(value, key, folder=True)


def hydra_main(overrides: list[str] | None = None, prog: str = "paint-rl train") -> int:
    """Run the Hydra app on ``overrides`` (``None``: this process's arguments)."""
    register_configs()
    if overrides is not None:
        sys.argv = [prog, *overrides]
    try:
        check_run_dirs(sys.argv[1:])
    except OSError as exc:
        logging.getLogger("paint_rl").error("%s", exc)
        raise SystemExit(2) from None
    train_app()
    return 0


def add_arguments(parser) -> None:  # the argument list belongs to Hydra (``paint-rl train --help``)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. algo=ppo_ssl seed=1")


def run(args) -> int:
    return hydra_main(list(args.overrides))
