"""The uniform random policy: the paper's random baseline, the SSL rollouts' painter, the painter's floor."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

__all__ = ["UniformPolicy", "random_policy"]


class UniformPolicy(TensorDictModuleBase):
    """Actions drawn uniformly from ``[0, 1]^A`` with a seeded generator (the paper's random policy).

    Args:
        action_dim: ``A`` (6 for the painting env).
        generator: the source of randomness (a fresh unseeded one when ``None``).
        action_key: where the action is written.
    """

    def __init__(
        self, action_dim: int = 6, generator: torch.Generator | None = None, action_key: str = "action"
    ):
        super().__init__()
        self.action_dim = int(action_dim)
        self.generator = generator if generator is not None else torch.Generator()
        self.in_keys = []
        self.out_keys = [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        shape = (*tensordict.batch_size, self.action_dim)
        device = self.generator.device
        action = torch.rand(shape, generator=self.generator, device=device)
        tensordict.set(self.out_keys[0], action.to(tensordict.device or device))
        return tensordict


def random_policy(seed: int = 0) -> UniformPolicy:
    """A seeded :class:`UniformPolicy` on ``[0, 1]^6``, the baseline row of every evaluation."""
    return UniformPolicy(6, torch.Generator().manual_seed(seed))
