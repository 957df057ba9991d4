"""``PaintGymEnv``: the painting environment as a single Gymnasium env (``paint_rl/Paint-v0``).

A thin shell over :class:`paint_rl.envs.sim.PaintSim` (the simulation the TorchRL env runs, with a
batch of one) and :func:`paint_rl.envs.observation.build_observation`, for code that expects the Gymnasium API::

    import gymnasium
    import paint_rl  # registers paint_rl/Paint-v0

    env = gymnasium.make("paint_rl/Paint-v0", start="image", critic_condition=True)
    obs, info = env.reset(seed=0)

``gymnasium.make("paint_rl:paint_rl/Paint-v0")`` works without the import (Gymnasium imports
the module named before the colon). Gymnasium 1.x does not load plugins from package entry
points, so ``import paint_rl`` registers it (:mod:`paint_rl.envs.registration`).
"""

from __future__ import annotations

import logging
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from paint_rl.envs.observation import build_observation, observation_shape
from paint_rl.envs.registration import ENV_ID, register_envs
from paint_rl.envs.sim import PaintSim
from paint_rl.render.images import to_hwc8

log = logging.getLogger(__name__)

__all__ = ["ENV_ID", "PaintGymEnv", "register_envs"]  # the last two re-exported


class PaintGymEnv(gymnasium.Env):
    """One painting canvas with the Gymnasium API; the manual is ``docs/env.md``.

    **Action space.** ``Box(0, 1, (6,), float32)``: ``(dh, dw, width, r, g, b)``, decoded as in
    :class:`paint_rl.envs.painting_env.PaintingEnv`. Values outside [0, 1] are clamped; NaN or infinite values
    raise ``ValueError``.

    **Observation space.** ``Box(0, 1, (12, 41, 41), float32)`` (``layout="stacked"``) or
    ``Box(0, 1, (3, 82, 82), float32)`` (``layout="tiled"``): ``Obs(s, s*)``, the egocentric
    crops and global views of canvas and target (:func:`paint_rl.envs.observation.build_observation`).

    **Reward, starting state, episode end.** As :class:`paint_rl.envs.painting_env.PaintingEnv`: the fraction
    of the initial L2 loss removed by the stroke; a blank or other-image start canvas; truncated
    at ``max_steps``, optionally terminated by the critic condition.

    **Info.** ``loss`` (the L2 of the current canvas, Eq. 3, on [0, 1]), ``initial_loss`` and
    ``step_count``.

    **Seeding.** ``reset(seed=s)`` seeds Gymnasium's ``np_random``; every reset draws the seed of
    the simulation's ``torch.Generator`` from it, so a seeded reset fixes all that follows.

    **Options.** ``reset(options={"target": ..., "canvas": ..., "position": ...})`` starts from a
    given target ``(3, S, S)`` in [0, 1] (canvas and position optional), for fixed test sets.

    Args:
        layout: ``"stacked"`` or ``"tiled"``.
        obs_size: view side (41).
        render_mode: ``None`` or ``"rgb_array"`` (canvas and target side by side, uint8).
        **sim_kwargs: the arguments of :class:`paint_rl.envs.painting_env.PaintingEnv` (``canvas_size``,
            ``max_move``, ``width_range``, ``alpha``, ``max_steps``, ``t_min``,
            ``critic_condition``, ``start``, ``references``, ``n_patches``, ``augment``, ``brush``,
            ``device``, ``seed``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        *,
        layout: str = "stacked",
        obs_size: int = 41,
        render_mode: str | None = None,
        **sim_kwargs: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        self.layout, self.obs_size = layout, int(obs_size)
        shape = observation_shape(layout, self.obs_size)  # validates the layout
        self.render_mode = render_mode
        self.sim = PaintSim(**sim_kwargs)
        self.observation_space = spaces.Box(0.0, 1.0, shape=shape, dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, shape=(6,), dtype=np.float32)
        self._rng = torch.Generator(device=self.sim.device)
        self._state: dict[str, torch.Tensor] | None = None

    def _observation(self) -> np.ndarray:
        s = self._state
        obs = build_observation(
            s["canvas"], s["target"], s["position"], size=self.obs_size, layout=self.layout
        )
        return obs[0].cpu().numpy()

    def _info(self) -> dict[str, Any]:
        s = self._state
        return {
            "loss": float(s["loss"]),
            "initial_loss": float(s["initial_loss"]),
            "step_count": int(s["step_count"]),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._rng.manual_seed(int(self.np_random.integers(0, 2**63 - 1)))
        given = {}
        for key in ("target", "canvas", "position"):
            if options and options.get(key) is not None:
                value = np.asarray(options[key])  # dtype kept: the sim refuses integer images
                given[key] = torch.as_tensor(value if key != "position" else value.astype(np.float32))[None]
        self._state = self.sim.initial_state(1, self._rng, **given)
        return self._observation(), self._info()

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        raw = np.asarray(action)
        if raw.dtype.kind not in "fiu":
            raise ValueError(f"an action must be numbers in [0, 1], got dtype {raw.dtype}")
        if raw.dtype.kind != "f":
            raise ValueError(f"an action must be floating-point in [0, 1], got dtype {raw.dtype}")
        a = torch.as_tensor(raw.astype(np.float32), device=self.sim.device)  # float64 converted
        if a.numel() != 6:
            raise ValueError(f"an action has 6 values (dh, dw, width, r, g, b), got shape {tuple(a.shape)}")
        out = self.sim.step(self._state, a.reshape(1, 6))
        reward, terminated, truncated = (out.pop(k) for k in ("reward", "terminated", "truncated"))
        self._state = out
        return self._observation(), float(reward), bool(terminated), bool(truncated), self._info()

    def render(self) -> np.ndarray | None:
        """The canvas and the target side by side, ``(S, 2S + 1, 3)`` uint8 (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array" or self._state is None:
            return None
        canvas, target = (self._state[k][0] for k in ("canvas", "target"))
        gap = torch.ones_like(canvas[:, :, :1])
        return to_hwc8(torch.cat([canvas, gap, target], dim=2))
