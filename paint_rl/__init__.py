"""paint_rl: learning to paint with reinforcement learning and self-supervision, on TorchRL."""

from paint_rl.env import PaintingEnv, make_env
from paint_rl.gym_env import register_envs
from paint_rl.transforms import PaintObservation

__version__ = "0.1.0"

__all__ = ["PaintObservation", "PaintingEnv", "__version__", "make_env", "register_envs"]

register_envs()
