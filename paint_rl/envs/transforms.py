"""TorchRL transforms of the painting pipeline."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.envs import Transform

from paint_rl.envs.observation import build_observation, observation_shape

__all__ = ["PaintObservation"]


class PaintObservation(Transform):
    """Builds the policy's pixels ``Obs(s, s*)`` from canvas, target and brush position.

    Args:
        in_keys: ``(canvas, target, position)`` keys.
        out_keys: the observation key (default ``"observation"``).
        layout: ``"stacked"`` (12 x S x S, default) or ``"tiled"`` (3 x 2S x 2S, the paper's).
        size: view side ``S`` (41).

    Works on an env (``TransformedEnv``), on a replay buffer (``forward`` on sampled batches) and on
    any tensordict holding the three input keys with leading batch dims.
    """

    def __init__(
        self,
        in_keys: Sequence[str] = ("canvas", "target", "position"),
        out_keys: Sequence[str] = ("observation",),
        *,
        layout: str = "stacked",
        size: int = 41,
    ):
        observation_shape(layout, size)  # validates
        if len(in_keys) != 3 or len(out_keys) != 1:
            raise ValueError("PaintObservation takes 3 in_keys (canvas, target, position) and 1 out_key")
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.layout = layout
        self.size = size

    def _observe(self, td: TensorDictBase) -> TensorDictBase:
        canvas, target, position = (td.get(k) for k in self.in_keys)
        batch = canvas.shape[:-3]
        obs = build_observation(
            canvas.reshape(-1, *canvas.shape[-3:]),
            target.reshape(-1, *target.shape[-3:]),
            position.reshape(-1, 2),
            size=self.size,
            layout=self.layout,
        )
        td.set(self.out_keys[0], obs.reshape(*batch, *obs.shape[1:]))
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._observe(next_tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._observe(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = (*observation_spec.shape, *observation_shape(self.layout, self.size))
        observation_spec[self.out_keys[0]] = Bounded(0.0, 1.0, shape=shape, device=observation_spec.device)
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(layout={self.layout!r}, size={self.size}, out_key={self.out_keys[0]!r})"
        )
