"""``run(cfg) -> metrics``: a whole training run (what ``paint-rl train`` calls), dispatching on ``cfg.algo.name``."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from omegaconf import DictConfig

from paint_rl.train import schemes
from paint_rl.train.session import Run
from paint_rl.train.validation import validate

log = logging.getLogger(__name__)

__all__ = ["SCHEMES", "run"]


#: ``cfg.algo.name`` -> the scheme's loop over phases.
SCHEMES: dict[str, Callable[[Run], None]] = {
    "ppo": schemes.run_ppo,
    "ssl": schemes.run_ssl,
    "ppo_ssl": schemes.run_ppo_ssl,
    "bc": schemes.run_bc,
    "search": schemes.run_search,
}


def run(cfg: DictConfig | Any) -> dict[str, float]:
    """Train according to ``cfg`` (the composed ``paint_rl/conf/config.yaml``) and return the final metrics.

    Every value is checked first (:func:`paint_rl.train.validation.validate`): a bad one raises
    ``ValueError`` naming the key before anything is built or written.
    """
    validate(cfg)
    name = cfg.algo.name
    if name not in SCHEMES:
        raise ValueError(f"unknown algo.name {name!r} (known: {', '.join(sorted(SCHEMES))})")
    r = Run(cfg)
    log.info("training %s in %s: %d frames to go", name, r.out_dir, r.remaining_frames())
    if cfg.resume and r.state.frames > 0 and r.remaining_frames() == 0:
        # resumed at the end of its budget (e.g. a finished PPO checkpoint with algo=ppo_ssl): no
        # scheme may start another round
        log.info("the frame budget of %d frames is already spent: nothing left to train", r.state.frames)
    else:
        SCHEMES[name](r)
    metrics = r.finish()
    log.info("done at %d frames: %s", r.state.frames, {k: round(v, 3) for k, v in metrics.items()})
    return metrics
