"""Gymnasium registration of ``paint_rl/Paint-v0`` (imports only Gymnasium, so ``import paint_rl`` stays light).

Gymnasium 1.x loads no plugins from package entry points, so ``import paint_rl`` calls
:func:`register_envs`; the env class itself (:mod:`paint_rl.envs.gym_env`, which needs torch) is
imported only when ``gymnasium.make`` builds one.
"""

from __future__ import annotations

import gymnasium

__all__ = ["ENV_ID", "register_envs"]

ENV_ID = "paint_rl/Paint-v0"


def register_envs() -> None:
    """Register ``paint_rl/Paint-v0`` with Gymnasium (idempotent); ``import paint_rl`` calls it."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="paint_rl.envs.gym_env:PaintGymEnv")
