"""The paper's networks: a CNN trunk, a bounded stochastic actor and a value critic.

Trunk (paper, "Policy Network"): conv 64 x 8x8 stride 4, conv 64 x 4x4 stride 2, conv 64 x 3x3 stride 1,
fully connected 512, ReLU after every layer. The flattened size is derived from the observation shape,
so the stacked ``(12, 41, 41)`` and the tiled ``(3, 82, 82)`` layouts both work.

On a 41 x 41 observation the third convolution leaves one pixel: everything the heads see passes
through 64 numbers. ``fine=n`` (``model.fine_channels``) adds a branch that keeps the first
convolution's 9 x 9 map: a 1 x 1 convolution to ``n`` channels, flattened, through a linear layer
added to the 512-unit layer's input. That linear layer starts at zero, so a trunk grown from a
checkpoint without the branch computes exactly what the checkpoint did (:func:`grow_state`).

Action distribution: :class:`torchrl.modules.TanhNormal` with ``low=0, high=1`` (a Gaussian squashed
into ``[0, 1]^6``). Its deterministic action is the squashed location, and its log-probability is
finite for any action strictly inside the box, so behaviour cloning on actions clamped into
``(eps, 1 - eps)`` works (``eps = 1e-4`` gives a finite, moderate log-likelihood). A Beta distribution
would also do; TanhNormal is used because TorchRL's PPO and BC losses are tested against it.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator

__all__ = [
    "ACTION_DIM",
    "CNNTrunk",
    "GROWN_PARTS",
    "grow_state",
    "grown_part",
    "keep_channels_last",
    "make_actor",
    "make_critic",
    "make_models",
    "squash",
]

#: ``(dh, dw, width, r, g, b)``.
ACTION_DIM = 6


def squash(pre: torch.Tensor) -> torch.Tensor:
    """The actor's TanhNormal map from pre-tanh space onto ``[0, 1]`` (``low=0, high=1``)."""
    return 0.5 * (torch.tanh(pre) + 1.0)


class CNNTrunk(nn.Module):
    """The paper's convolutional trunk: three convolutions and a 512-unit layer, ReLU throughout.

    Args:
        obs_shape: ``(C, H, W)`` of one observation.
        channels: output channels of the three convolutions.
        hidden: units of the fully connected layer.
        fine: channels of the branch from the first convolution's map (0: none, the paper's trunk).
    """

    def __init__(self, obs_shape: Sequence[int], channels: int = 64, hidden: int = 512, fine: int = 0):
        super().__init__()
        if fine < 0:
            raise ValueError(f"the fine branch needs >= 0 channels, got {fine}")
        if len(obs_shape) != 3:
            raise ValueError(f"the CNN trunk needs a (C, H, W) observation shape, got {tuple(obs_shape)}")
        c, h, w = (int(x) for x in obs_shape)
        self.obs_shape = (c, h, w)
        self.convs = nn.Sequential(
            nn.Conv2d(c, channels, 8, stride=4),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 4, stride=2),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 3, stride=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        if min(h, w) < 36:  # 8/4 then 4/2 then 3/1 needs at least 36 px to leave one output pixel
            raise ValueError(f"observations of {h} x {w} px are too small for the 8-4-3 trunk (>= 36 px)")
        with torch.no_grad():
            first = self.convs[:2](torch.zeros(1, c, h, w))
            flat = self.convs[2:](first).shape[1]
        self.fc = nn.Sequential(nn.Linear(flat, hidden), nn.ReLU())
        self.fine = None
        if fine:
            cells = first.shape[-2] * first.shape[-1]
            self.fine = nn.Sequential(
                nn.Conv2d(channels, fine, 1), nn.ReLU(), nn.Flatten(), nn.Linear(fine * cells, hidden)
            )
            nn.init.zeros_(self.fine[-1].weight)
            nn.init.zeros_(self.fine[-1].bias)
        self.out_features = hidden
        self.use_memory_format(torch.channels_last)

    def use_memory_format(self, memory_format: torch.memory_format) -> CNNTrunk:
        """Run the convolutions in ``memory_format``; returns the trunk.

        The default, ``torch.channels_last`` (NHWC), computes the same function as
        ``torch.contiguous_format`` (NCHW) to float rounding and was faster on the 2-core
        development CPU: about 1.2x the forward pass at the painter's batches and a training step
        (``bench/channels_last.py``, docs/performance.md). The weights themselves stay ordinary
        contiguous (NCHW) parameters, so that anything that needs them contiguous works as before
        (TorchRL's Ray weight sync over Gloo, SB3's orthogonal init, ``view``); each forward pass
        takes a channels-last copy of them (a few hundred KB), through ``permute`` and
        ``contiguous``, which ``vmap`` (TorchRL's losses) supports.
        """
        if memory_format not in (torch.channels_last, torch.contiguous_format):
            raise ValueError(
                f"memory_format must be torch.channels_last or torch.contiguous_format, got {memory_format}"
            )
        self.memory_format = memory_format
        return self

    def _run(self, layers: Sequence[nn.Module], x: torch.Tensor) -> torch.Tensor:
        """``layers`` applied to ``x`` in turn, their convolutions in :attr:`memory_format` (the outputs
        follow the weights). ``layers`` may be the trunk's or any others' (the spatial actor's)."""
        for layer in layers:
            if isinstance(layer, nn.Conv2d) and self.memory_format is torch.channels_last:
                weight = layer.weight.permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)
                x = layer._conv_forward(x, weight, layer.bias)  # the layer's own padding, stride, ...
            else:
                x = layer(x)
        return x

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        batch = obs.shape[:-3]
        x = obs.reshape(-1, *obs.shape[-3:])
        if self.fine is None:
            x = self.fc(self._run(self.convs, x))
        else:
            first = self._run(self.convs[:2], x)
            x = self.fc[1](self.fc[0](self._run(self.convs[2:], first)) + self._run(self.fine, first))
        return x.reshape(*batch, self.out_features)


def keep_channels_last(module: nn.Module) -> nn.Module:
    """Store the convolution weights of a network that is only run, never trained or synced again,
    channels-last, in place; returns ``module``.

    A :class:`CNNTrunk` running channels-last convolves with a channels-last copy of each weight,
    taken every forward pass (:meth:`CNNTrunk.use_memory_format`). With the weights stored that way
    the copy is the weight itself: the same numbers in the same layout, so the same outputs, without
    the copies. For the painter's policy, loaded from a checkpoint and then only run. Not for a
    network being trained or whose weights are sent to other processes (TorchRL's collectors write
    them in place, Ray's sync needs them NCHW). Modules with a trunk that runs NCHW are left as
    they are.
    """
    trunks = [m for m in module.modules() if isinstance(m, CNNTrunk)]
    if not trunks or any(t.memory_format is not torch.channels_last for t in trunks):
        return module
    with torch.no_grad():
        for layer in module.modules():
            if isinstance(layer, nn.Conv2d):
                layer.weight.data = layer.weight.data.contiguous(memory_format=torch.channels_last)
    return module


#: The parts a module may have that an older checkpoint lacks, started with a zero output
#: (:func:`grow_state`): the marker in their state keys, and their name in messages.
GROWN_PARTS = {".fine.": "the fine branch", ".pick.": "the selection head"}


def grown_part(key: str) -> str | None:
    """The name of the :data:`GROWN_PARTS` part the state key ``key`` belongs to, or ``None``."""
    return next((name for marker, name in GROWN_PARTS.items() if marker in f".{key}"), None)


def grow_state(module: nn.Module, state: dict[str, torch.Tensor]) -> list[str]:
    """Load ``state`` into ``module``, keeping the module's own (zero-started) fine branches and
    selection heads (the spatial actor's ``pick``) where ``state`` has none; returns the names so kept.

    Anything else that does not match (a missing or extra weight, another shape) raises
    ``RuntimeError`` as ``load_state_dict`` does.
    """
    own = module.state_dict()
    kept = [k for k in own if k not in state and grown_part(k) is not None]
    module.load_state_dict({**state, **{k: own[k] for k in kept}})
    return kept


def make_actor(
    obs_shape: Sequence[int],
    *,
    trunk: CNNTrunk | None = None,
    channels: int = 64,
    hidden: int = 512,
    fine: int = 0,
    min_scale: float = 1e-3,
    in_key: str = "observation",
) -> ProbabilisticActor:
    """A TanhNormal actor on ``[0, 1]^6`` reading ``in_key`` and writing ``"action"``.

    Also writes ``loc``, ``scale`` and the log-probability of the sampled action (the key
    :class:`~torchrl.objectives.ClipPPOLoss` expects). Pass ``trunk`` to share one with the critic.
    """
    trunk = trunk if trunk is not None else CNNTrunk(obs_shape, channels, hidden, fine)
    head = nn.Linear(trunk.out_features, 2 * ACTION_DIM)
    net = nn.Sequential(
        trunk, head, NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=min_scale)
    )
    module = TensorDictModule(net, in_keys=[in_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": 0.0, "high": 1.0},
        return_log_prob=True,
    )


def make_critic(
    obs_shape: Sequence[int],
    *,
    trunk: CNNTrunk | None = None,
    channels: int = 64,
    hidden: int = 512,
    fine: int = 0,
    in_key: str = "observation",
) -> ValueOperator:
    """A value network reading ``in_key`` and writing ``"state_value"`` ``(..., 1)``."""
    trunk = trunk if trunk is not None else CNNTrunk(obs_shape, channels, hidden, fine)
    return ValueOperator(nn.Sequential(trunk, nn.Linear(trunk.out_features, 1)), in_keys=[in_key])


def make_models(
    obs_shape: Sequence[int],
    *,
    channels: int = 64,
    hidden: int = 512,
    shared_trunk: bool = False,
    fine: int = 0,
    min_scale: float = 1e-3,
) -> tuple[ProbabilisticActor, ValueOperator]:
    """Actor and critic with separate trunks (default) or one shared trunk (see :class:`CNNTrunk`,
    also for ``fine``). The spatial mixture actor's pair is :func:`paint_rl.learn.spatial.make_spatial_models`."""
    if shared_trunk:
        actor_trunk = critic_trunk = CNNTrunk(obs_shape, channels, hidden, fine)
    else:
        actor_trunk = CNNTrunk(obs_shape, channels, hidden, fine)
        critic_trunk = CNNTrunk(obs_shape, channels, hidden, fine)
    actor = make_actor(obs_shape, trunk=actor_trunk, min_scale=min_scale)
    critic = make_critic(obs_shape, trunk=critic_trunk)
    return actor, critic
