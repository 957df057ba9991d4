"""Stable-Baselines3 PPO with the paper's CNN on the painting env: the pieces the benches share.

* :func:`make_ppo`: SB3's ``PPO`` with the paper's trunk (:class:`paint_rl.learn.models.CNNTrunk`:
  64 x 8x8/4, 64 x 4x4/2, 64 x 3x3/1, FC 512) as a custom features extractor, separate trunks for
  actor and critic, linear heads, SB3's diagonal Gaussian clipped to the action box.
* :func:`make_vec_env`: ``n`` copies of the Gymnasium env ``paint_rl/Paint-v0`` in a ``DummyVecEnv``
  (the paper trained on 16 parallel envs).
* :class:`SB3Policy`: an SB3 model as a TensorDict policy (deterministic ``predict``), so that
  :func:`paint_rl.envs.benchmarks.evaluate` scores it on the same benchmark env as paint_rl's actors.

stable-baselines3 is the ``bench`` extra (``pip install 'paint_rl[bench]'``); it is imported only when
one of these is used, and :func:`require_sb3` turns its absence into an ``ImportError`` that says so.
"""

from __future__ import annotations

import functools
from typing import Any

import torch

#: What to do when stable-baselines3 is missing.
SB3_HINT = "pip install 'paint_rl[bench]' (or pip install stable-baselines3)"


def require_sb3():
    """The ``stable_baselines3`` module, or an ``ImportError`` naming the package and how to install it."""
    try:
        import stable_baselines3
    except ImportError as exc:
        raise ImportError(f"stable-baselines3 is not installed ({exc}); {SB3_HINT}") from exc
    return stable_baselines3


@functools.cache
def paper_cnn_extractor() -> type:
    """SB3 ``BaseFeaturesExtractor`` subclass around the paper's trunk (512 features)."""
    require_sb3()
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    from paint_rl.learn.models import CNNTrunk

    class PaperCNN(BaseFeaturesExtractor):
        def __init__(self, observation_space):
            super().__init__(observation_space, features_dim=512)
            self.trunk = CNNTrunk(observation_space.shape)

        def forward(self, obs):
            return self.trunk(obs)

    return PaperCNN


def make_ppo(
    vec_env,
    *,
    n_steps: int,
    epochs: int,
    batch_size: int,
    seed: int,
    learning_rate: float = 3e-4,
    device: str = "cpu",
    **ppo_kwargs: Any,
):
    """SB3 ``PPO`` on ``vec_env`` with the paper's CNN (separate trunks, linear heads, no image scaling).

    ``n_steps`` is per env (``n_steps x vec_env.num_envs`` frames per update); ``ppo_kwargs`` go to
    ``PPO`` unchanged (SB3's defaults otherwise).
    """
    require_sb3()
    from stable_baselines3 import PPO

    return PPO(
        "CnnPolicy",
        vec_env,
        n_steps=n_steps,
        batch_size=batch_size,
        n_epochs=epochs,
        learning_rate=learning_rate,
        policy_kwargs={
            "features_extractor_class": paper_cnn_extractor(),
            "share_features_extractor": False,
            "net_arch": [],
            "normalize_images": False,
        },
        seed=seed,
        device=device,
        verbose=0,
        **ppo_kwargs,
    )


def make_vec_env(n: int, env_kwargs: dict):
    """``n`` copies of ``paint_rl/Paint-v0`` (``gymnasium.make(ENV_ID, **env_kwargs)``) in a ``DummyVecEnv``.

    Seed them through the model (``PPO(seed=s)`` resets copy ``i`` with seed ``s + i``).
    """
    require_sb3()
    import gymnasium
    from stable_baselines3.common.vec_env import DummyVecEnv

    from paint_rl.envs.registration import ENV_ID, register_envs

    register_envs()
    return DummyVecEnv([lambda: gymnasium.make(ENV_ID, **env_kwargs) for _ in range(n)])


class SB3Policy:
    """An SB3 model as a TensorDict policy: reads ``"observation"`` ``(B, C, H, W)``, writes ``"action"``.

    The action is ``model.predict(obs, deterministic=True)``: the Gaussian's mean clipped to the
    action box, what SB3 itself would execute in the Gymnasium env for the same observation.
    """

    def __init__(self, model):
        self.model = model

    def __call__(self, td):
        obs = td.get("observation")
        action, _ = self.model.predict(obs.cpu().numpy(), deterministic=True)
        action = torch.as_tensor(action, dtype=torch.float32, device=obs.device)
        td.set("action", action.reshape(*td.batch_size, -1))
        return td
