"""paint_rl: learning to paint with reinforcement learning and self-supervision, on TorchRL.

The package is layered, lowest first (``docs/architecture.md``): ``render`` < ``envs`` < ``learn`` <
``train`` < ``painter`` < ``eval`` < ``cli``; a module imports only from its own layer or lower ones.
The names below load on first use, so ``import paint_rl`` (and ``paint-rl --help``) stays light.
"""

from __future__ import annotations

import importlib

from paint_rl.envs.registration import register_envs

__version__ = "0.1.0"

_EXPORTS = {
    "PaintingEnv": "paint_rl.envs.painting_env",
    "make_env": "paint_rl.envs.painting_env",
    "PaintObservation": "paint_rl.envs.transforms",
}

__all__ = ["PaintObservation", "PaintingEnv", "__version__", "make_env", "register_envs"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'paint_rl' has no attribute {name!r}")


register_envs()
