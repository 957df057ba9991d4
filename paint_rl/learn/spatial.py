"""A spatial mixture actor: one Gaussian per cell of the brush's neighbourhood.

The paper's actor (:func:`paint_rl.learn.models.make_actor`) is one Gaussian over the stroke
``(dh, dw, width, r, g, b)``. When several strokes are about equally good (two dark regions left
and right of the brush) the best-of-K target it clones jumps between them, and a single Gaussian
fitted to both sits between them: the mid-sized dab in the middle that the bundled policy paints.

This actor keeps the modes apart. On the observation's egocentric crop (41 x 41 px centred on the
brush, the reach of one stroke at the default ``max_move``), at every cell of the paper's trunk's
first feature map (9 x 9 cells of 4 px) it writes

* a logit: how likely the stroke *ends* in that cell,
* a Gaussian over all six action entries (pre-tanh, as TanhNormal): the end point within about a
  cell of the cell's centre, and the width and colour for a stroke ending there.

The cells' features are the trunk's first convolution (:class:`~paint_rl.learn.models.CNNTrunk`)
plus the trunk's 512-unit global features, broadcast onto every cell. The action distribution :class:`SpatialMixture` is
the mixture of those squashed Gaussians: sampling picks a cell, then a stroke; its log-density is
exact (a log-sum-exp over cells), so TorchRL's ``BCLoss`` (NLL) and ``ClipPPOLoss`` (whose entropy
bonus falls back to a Monte-Carlo estimate) work unchanged. The deterministic action is the mean of
the most likely cell's Gaussian, or, with a selection head (``pick``, :class:`PickHead`), of the
cell that the head scores highest.

``prior=True`` (``model=spatial_prior``) builds the mixture around the paper's Gaussian head, so that
a run warm-started from a Gaussian actor's checkpoint (:func:`spatial_state_from_gaussian`) begins
as that actor's policy and learns the cells' modes on top of it (:class:`SpatialActorNet`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from tensordict.nn.utils import mappings
from torch import Tensor, nn
from torch.distributions import Distribution, constraints
from torch.nn import functional as F
from torchrl.modules import ProbabilisticActor

from paint_rl.learn.models import ACTION_DIM, CNNTrunk, make_critic, squash

__all__ = [
    "PickHead",
    "SpatialActorNet",
    "SpatialMixture",
    "make_spatial_actor",
    "make_spatial_models",
    "spatial_state_from_gaussian",
]

#: Squashed values are kept this far inside (0, 1) when a log-density is taken (as ``TanhNormal``).
_EDGE = 1e-6


class SpatialMixture(Distribution):
    """A mixture over ``G`` cells of Gaussians in pre-tanh space, squashed onto ``[0, 1]^A``.

    Args:
        logits: ``(..., G)`` unnormalised cell log-probabilities.
        loc, scale: ``(..., G, A)`` the cells' Gaussians (pre-tanh).
        pick: ``(..., G)`` optional scores of a selection head: the deterministic action is then
            the mean of the cell that scores highest, not of the most likely one (sampling and the
            log-density do not read it).
    """

    arg_constraints = {"logits": constraints.real_vector}
    support = constraints.unit_interval
    has_rsample = False

    def __init__(
        self,
        logits: Tensor,
        loc: Tensor,
        scale: Tensor,
        pick: Tensor | None = None,
        validate_args: bool | None = False,
    ):
        if loc.shape != scale.shape or loc.shape[:-1] != logits.shape:
            raise ValueError(
                f"logits (..., G) and loc, scale (..., G, A) do not match: {tuple(logits.shape)}, "
                f"{tuple(loc.shape)}, {tuple(scale.shape)}"
            )
        if pick is not None and pick.shape != logits.shape:
            raise ValueError(f"pick {tuple(pick.shape)} does not match logits {tuple(logits.shape)}")
        self.logits = logits - logits.logsumexp(-1, keepdim=True)
        self.loc, self.scale = loc, scale
        self.pick = pick
        super().__init__(logits.shape[:-1], loc.shape[-1:], validate_args=False)

    def _cell(self, index: Tensor) -> tuple[Tensor, Tensor]:
        """``loc`` and ``scale`` of the cells ``index`` (shape ``(*S, *batch)``)."""
        a = self.loc.shape[-1]
        lead = index.shape[: index.dim() - len(self.batch_shape)]
        loc = self.loc.expand(*lead, *self.loc.shape)
        scale = self.scale.expand(*lead, *self.scale.shape)
        gather = index[..., None, None].expand(*index.shape, 1, a)
        return loc.gather(-2, gather)[..., 0, :], scale.gather(-2, gather)[..., 0, :]

    @property
    def chosen(self) -> Tensor:
        """``(...,)`` the cell of the deterministic action: the highest ``pick`` score where there is
        one, else the most likely cell."""
        return (self.logits if self.pick is None else self.pick).argmax(-1)

    @property
    def deterministic_sample(self) -> Tensor:
        """The squashed mean of the chosen cell's Gaussian (:attr:`chosen`)."""
        loc, _ = self._cell(self.chosen)
        return squash(loc)

    @property
    def mode(self) -> Tensor:
        return self.deterministic_sample

    def sample(self, sample_shape: torch.Size | Sequence[int] = ()) -> Tensor:
        with torch.no_grad():
            shape = torch.Size(sample_shape)
            cells = torch.distributions.Categorical(logits=self.logits).sample(shape)
            loc, scale = self._cell(cells)
            return squash(loc + scale * torch.randn_like(loc))

    def log_prob(self, value: Tensor) -> Tensor:
        v = value.clamp(_EDGE, 1.0 - _EDGE)
        pre = torch.atanh(2.0 * v - 1.0)
        z = (pre.unsqueeze(-2) - self.loc) / self.scale  # (..., G, A)
        normal = -0.5 * z.pow(2) - self.scale.log() - 0.5 * math.log(2 * math.pi)
        mixed = (self.logits + normal.sum(-1)).logsumexp(-1)
        # a = (tanh(u) + 1) / 2, so da/du = 2 a (1 - a)
        return mixed - torch.log(2.0 * v * (1.0 - v)).sum(-1)

    # no entropy(): a mixture has no closed form, and TorchRL's losses estimate it by Monte Carlo
    # when a distribution does not override Distribution.entropy


class PickHead(nn.Module):
    """The selection head's own scores ``(N, G)`` of the cells: a 3 x 3 convolution of the trunk's
    cell features plus the global features' projection, a ReLU, and a 1 x 1 output started at zero
    (so a fresh head, or one grown onto a checkpoint without it, changes nothing)."""

    def __init__(self, channels: int, hidden: int, width: int):
        super().__init__()
        self.mix = nn.Conv2d(channels, width, 3, padding=1)
        self.context = nn.Linear(hidden, width)
        self.out = nn.Conv2d(width, 1, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, cells: Tensor, glob: Tensor, run) -> Tensor:
        y = F.relu(run([self.mix], cells) + self.context(glob)[:, :, None, None])
        return run([self.out], y).flatten(1)


class SpatialActorNet(nn.Module):
    """Observation ``(..., C, H, W)`` -> ``logits (..., G)``, ``loc``, ``scale (..., G, 6)``.

    The cells are the output grid of the trunk's first convolution (8 x 8, stride 4: 9 x 9 cells of
    4 px on a 41 x 41 observation), so the spatial branch costs one 3 x 3 convolution and a 1 x 1
    head on top of the paper's trunk. Cell ``(i, j)``'s end point starts at the centre of its
    receptive field, mapped to the action range as if the crop spanned ``[-max_move, max_move]``
    (true for the default ``max_move = S // 2`` and a crop of the canvas size), and may move by up
    to ``reach`` cells.

    Args:
        obs_shape: ``(C, H, W)`` of one (stacked) observation; its first channels are taken to be
            the egocentric crops centred on the brush.
        channels, hidden: the CNN trunk's sizes.
        reach: how far (in cells) a cell's end point may move from its centre.
        min_scale: lower bound of the Gaussians' scale.
        mix_kernel, mix_channels: the convolution that mixes the cells' features before the head:
            its kernel side (odd; 1 reads each cell alone) and channels (0: ``channels``). The
            default 3 x 3 at the trunk's width costs about two thirds of the trunk's multiply-adds;
            ``mix_kernel=1, mix_channels=32`` about a twentieth.
        prior: also carry the paper's Gaussian head (``base``, on the trunk's global features) and
            build the mixture around it: each cell's logit is offset by the log-density (in pre-tanh
            space) of the Gaussian's end point at the cell's centre; the end point of the cells near
            the Gaussian's (within ``reach`` on an axis) starts there (or 0.76 of the reach towards
            it), the others' at their centres; the width and colour are the Gaussian's plus the
            cell's own terms, their scale the Gaussian's times the cell's factor. The spatial head
            starts at zero, so with the trunk and ``base`` copied from a Gaussian actor
            (:func:`spatial_state_from_gaussian`) the mixture's deterministic action is that
            actor's (the most likely cell is a neighbour of the Gaussian's end point) and training
            starts from that policy (``model=spatial_prior``, ``algo.init``).
        pick: the channels of a selection head (0: none). With one, the net also writes ``pick``
            ``(..., G)``, the scores by which the deterministic action chooses its cell
            (:class:`SpatialMixture`): the cell logits (without their gradient) plus the head's own
            scores (:class:`PickHead`), zero at the start. Trained by ``algo.search_cell_weight``, it
            learns which cell's mean stroke gains most without moving the logits that sampling and
            cloning use.
    """

    def __init__(
        self,
        obs_shape: Sequence[int],
        *,
        channels: int = 64,
        hidden: int = 512,
        reach: float = 1.5,
        min_scale: float = 1e-3,
        prior: bool = False,
        mix_kernel: int = 3,
        mix_channels: int = 0,
        pick: int = 0,
    ):
        super().__init__()
        if mix_kernel < 1 or mix_kernel % 2 == 0:
            raise ValueError(f"mix_kernel must be an odd integer >= 1, got {mix_kernel}")
        if mix_channels < 0:
            raise ValueError(f"mix_channels must be >= 0 (0: the trunk's channels), got {mix_channels}")
        mixed = int(mix_channels) or int(channels)
        c, h, w = (int(x) for x in obs_shape)
        self.obs_shape = (c, h, w)
        self.trunk = CNNTrunk(obs_shape, channels, hidden)
        self.context = nn.Linear(hidden, mixed)
        self.mix = nn.Conv2d(channels, mixed, int(mix_kernel), padding=int(mix_kernel) // 2)
        self.head = nn.Conv2d(mixed, 1 + 2 * ACTION_DIM, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        if int(pick) < 0:
            raise ValueError(f"pick must be >= 0 (0: no selection head), got {pick}")
        self.pick = PickHead(channels, hidden, int(pick)) if pick else None
        first = self.trunk.convs[0]
        with torch.no_grad():
            gh, gw = first(torch.zeros(1, c, h, w)).shape[-2:]
        self.grid = (int(gh), int(gw))
        (kh, kw), (sh, sw) = first.kernel_size, first.stride
        rows = (torch.arange(gh) * sh + (kh - 1) / 2 - (h - 1) / 2) / max(h - 1, 1) + 0.5
        cols = (torch.arange(gw) * sw + (kw - 1) / 2 - (w - 1) / 2) / max(w - 1, 1) + 0.5
        centre = torch.stack(torch.meshgrid(rows, cols, indexing="ij"), -1).reshape(-1, 2)
        self.register_buffer("centre", centre.float(), persistent=False)
        cell = torch.tensor([sh / max(h - 1, 1), sw / max(w - 1, 1)])
        self.register_buffer("reach", float(reach) * cell, persistent=False)
        self.min_scale = float(min_scale)
        # softplus(0 + bias) is the scale a fresh head writes: about a cell for the end point (in
        # pre-tanh units, twice the action's at the centre), so that each cell starts responsible for
        # its own neighbourhood; 1 for the width and colour, as NormalParamExtractor's default
        start = torch.ones(ACTION_DIM)
        start[:2] = 2.0 * float(cell.mean())
        self.register_buffer("_scale_bias", torch.log(torch.expm1(start)), persistent=False)
        # with the prior, the cells' width and colour scale is the base's times softplus(raw + that
        # bias): 1 for a fresh head
        self.base = nn.Linear(hidden, 2 * ACTION_DIM) if prior else None
        self._base_scale = mappings("biased_softplus_1.0")  # NormalParamExtractor's, as make_actor's

    def features(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """The trunk's cell features ``(N, channels, gh, gw)`` (its first convolution and ReLU) and
        global features ``(N, hidden)`` of observations ``x`` ``(N, C, H, W)``."""
        convs = self.trunk.convs
        run = self.trunk._run  # every convolution in the trunk's memory format (channels-last by default)
        cells = run(convs[:2], x)
        return cells, self.trunk.fc(run(convs[2:], cells))

    def forward(self, obs: Tensor) -> tuple[Tensor, ...]:
        batch = obs.shape[:-3]
        cells, glob = self.features(obs.reshape(-1, *obs.shape[-3:]))
        return self.heads(cells, glob, batch)

    def heads(self, cells: Tensor, glob: Tensor, batch: Sequence[int] | None = None) -> tuple[Tensor, ...]:
        """:meth:`forward`'s outputs from the trunk's :meth:`features` (``batch``: the observations'
        batch shape, ``(N,)`` by default), for callers that keep the features too."""
        batch = (cells.shape[0],) if batch is None else tuple(batch)
        run = self.trunk._run
        y = F.relu(run([self.mix], cells) + self.context(glob)[:, :, None, None])
        out = run([self.head], y).flatten(2).transpose(1, 2)  # (N, G, 13)
        logits = out[..., 0]
        raw_loc, raw_scale = out[..., 1 : 1 + ACTION_DIM], out[..., 1 + ACTION_DIM :]
        shift = raw_loc[..., :2]
        own_scale = F.softplus(
            raw_scale + self._scale_bias
        )  # the cells' own scales (factors, with the prior)
        if self.base is not None:
            base_loc, base_scale = self._base(glob)
            logits, shift, raw_loc, own_scale = self._around(
                base_loc, base_scale, logits, shift, raw_loc, own_scale
            )
        scale = own_scale + self.min_scale
        end = (self.centre + self.reach * torch.tanh(shift)).clamp(1e-3, 1.0 - 1e-3)
        loc = torch.cat([torch.atanh(2.0 * end - 1.0), raw_loc[..., 2:]], -1)
        g = logits.shape[-1]
        out = (
            logits.reshape(*batch, g),
            loc.reshape(*batch, g, ACTION_DIM),
            scale.reshape(*batch, g, ACTION_DIM),
        )
        if self.pick is None:
            return out
        pick = logits.detach() + self.pick(cells, glob, run)
        return (*out, pick.reshape(*batch, g))

    def _base(self, glob: Tensor) -> tuple[Tensor, Tensor]:
        """The Gaussian head's ``loc, scale`` ``(N, 6)``, mapped as :func:`~paint_rl.learn.models.make_actor`
        maps them (``biased_softplus_1.0``, ``min_scale``)."""
        loc, raw = self.base(glob).chunk(2, -1)
        return loc, self._base_scale(raw).clamp_min(self.min_scale)

    def _around(self, base_loc, base_scale, logits, shift, raw_loc, own_scale):
        """The mixture's terms around the base Gaussian (``prior=True``, see the class)."""
        a = self.centre.clamp(_EDGE, 1.0 - _EDGE)  # (G, 2) cell centres in action space
        u = torch.atanh(2.0 * a - 1.0)
        z = (u - base_loc[:, None, :2]) / base_scale[:, None, :2]
        # the density in pre-tanh space: its largest cell is a neighbour of the Gaussian's end point
        # (in action space the squashed density can peak at the edges instead)
        density = -0.5 * z.pow(2) - base_scale[:, None, :2].log()
        logits = logits + density.sum(-1)
        # the cells near the Gaussian's end point (within reach on an axis) start with their end point
        # there, or 0.76 of their reach towards it (the last cell of a row is 0.74 of its reach from
        # the edge); the others at their own centres, where tanh is not saturated and they can learn
        # modes of their own
        d = squash(base_loc[:, None, :2]) - self.centre
        near = d.abs() < self.reach
        shift = shift + torch.where(near, torch.atanh((d / self.reach).clamp(-0.76, 0.76)), 0.0)
        raw_loc = torch.cat([raw_loc[..., :2], raw_loc[..., 2:] + base_loc[:, None, 2:]], -1)
        own_scale = torch.cat([own_scale[..., :2], base_scale[:, None, 2:] * own_scale[..., 2:]], -1)
        return logits, shift, raw_loc, own_scale


def make_spatial_actor(
    obs_shape: Sequence[int],
    *,
    channels: int = 64,
    hidden: int = 512,
    reach: float = 1.5,
    min_scale: float = 1e-3,
    prior: bool = False,
    mix_kernel: int = 3,
    mix_channels: int = 0,
    pick: int = 0,
    in_key: str = "observation",
) -> ProbabilisticActor:
    """A :class:`SpatialMixture` actor reading ``in_key`` and writing ``"action"`` (and ``logits``,
    ``loc``, ``scale``, with a selection head (``pick > 0``) also ``pick``, and the sample's log-probability, as
    :func:`~paint_rl.learn.models.make_actor`)."""
    if len(obs_shape) != 3:
        raise ValueError(f"the spatial actor needs a (C, H, W) observation shape, got {tuple(obs_shape)}")
    net = SpatialActorNet(
        obs_shape,
        channels=channels,
        hidden=hidden,
        reach=reach,
        min_scale=min_scale,
        prior=prior,
        mix_kernel=mix_kernel,
        mix_channels=mix_channels,
        pick=pick,
    )
    keys = ["logits", "loc", "scale"] + (["pick"] if pick else [])
    module = TensorDictModule(net, in_keys=[in_key], out_keys=keys)
    return ProbabilisticActor(
        module,
        in_keys=keys,
        out_keys=["action"],
        distribution_class=SpatialMixture,
        return_log_prob=True,
    )


def make_spatial_models(
    obs_shape: Sequence[int],
    *,
    channels: int = 64,
    hidden: int = 512,
    shared_trunk: bool = False,
    min_scale: float = 1e-3,
    prior: bool = False,
    mix_kernel: int = 3,
    mix_channels: int = 0,
    pick: int = 0,
):
    """The spatial actor and the paper's critic, each with its own trunk (``model=spatial``)."""
    if shared_trunk:
        raise ValueError("model.name=spatial does not share its trunk with the critic (shared_trunk=false)")
    actor = make_spatial_actor(
        obs_shape,
        channels=channels,
        hidden=hidden,
        min_scale=min_scale,
        prior=prior,
        mix_kernel=mix_kernel,
        mix_channels=mix_channels,
        pick=pick,
    )
    return actor, make_critic(obs_shape, channels=channels, hidden=hidden)


#: Where the paper's actor (:func:`~paint_rl.learn.models.make_actor`) keeps its trunk and head, and
#: where the spatial actor keeps them (``prior=True``).
_GAUSSIAN_PREFIXES = {
    "module.0.module.0.": "module.0.module.trunk.",
    "module.0.module.1.": "module.0.module.base.",
}


def spatial_state_from_gaussian(
    spatial_actor: nn.Module, gaussian_state: dict[str, Tensor]
) -> dict[str, Tensor]:
    """A state dict for ``spatial_actor`` (built with ``prior=True``) that takes its trunk and its
    ``base`` head from a Gaussian actor's state dict, and its spatial branch (zero head) from itself.

    Raises ``ValueError`` for a state that is not a plain Gaussian actor's (a fine branch, another
    layout of keys) or a spatial actor without the prior.
    """
    own = spatial_actor.state_dict()
    if not any(k.startswith("module.0.module.base.") for k in own):
        raise ValueError("the spatial actor has no base head to start from a Gaussian actor (prior=False)")
    state = {}
    for key, value in gaussian_state.items():
        prefix = next((p for p in _GAUSSIAN_PREFIXES if key.startswith(p)), None)
        if prefix is None or ".fine." in key:
            raise ValueError(f"not a weight of the paper's Gaussian actor: {key!r}")
        state[_GAUSSIAN_PREFIXES[prefix] + key[len(prefix) :]] = value
    missing = [
        k for k in own if k.startswith(("module.0.module.trunk.", "module.0.module.base.")) and k not in state
    ]
    if missing:
        raise ValueError(f"the Gaussian actor lacks {missing[:3]}")
    return {**own, **state}
