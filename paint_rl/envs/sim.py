"""``PaintSim``: the painting simulation on plain tensors (start states, the stroke step, reward, end).

The TorchRL env (:mod:`paint_rl.envs.painting_env`) and the Gymnasium env
(:mod:`paint_rl.envs.gym_env`) both run this code, so they paint and score alike.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
from typing import Literal

import torch
from torch import Tensor

from paint_rl.envs.data import ImageSource, PatchBank
from paint_rl.render.brushes import Brush, get_brush
from paint_rl.render.raster import render_strokes

log = logging.getLogger(__name__)

__all__ = [
    "MIN_INITIAL_LOSS",
    "STATE_KEYS",
    "ActionDecoder",
    "PaintSim",
    "check_action",
    "l2_loss",
    "CHANNEL_ORDERS",
    "augment_patches",
    "dihedral_indices",
    "make_bank",
]

#: Initial losses at or under this are treated as "nothing to paint" (the sampler avoids them and the
#: reward's denominator never goes below it).
MIN_INITIAL_LOSS = 1e-4

#: The state entries of one episode, as :class:`PaintSim` creates and advances them.
STATE_KEYS = ("canvas", "target", "position", "step_count", "initial_loss", "loss")


def l2_loss(canvas: Tensor, target: Tensor) -> Tensor:
    """Paper Eq. 3: the mean over channels and pixels of the squared difference, ``(B, 1)``, on [0, 1]."""
    diff = (canvas - target).flatten(1)
    return torch.linalg.vector_norm(diff, dim=1, keepdim=True).square_().div_(diff.shape[1])


#: Values per action: ``(dh, dw, width, r, g, b)``.
ACTION_DIM = 6
#: How far a given image may stray outside [0, 1] (rounding) before it is refused.
IMAGE_TOLERANCE = 1e-3


def check_action(action: Tensor, batch: int | None = None) -> None:
    """Raise ``ValueError`` if ``action`` is not a floating ``(B, 6)`` tensor of finite values.

    ``batch``: the expected ``B`` (``None``: any). Values outside [0, 1] are not an error: the
    decoder clamps them (the TanhNormal policies never leave the range).
    """
    if not isinstance(action, Tensor):
        raise ValueError(f"action must be a tensor, got {type(action).__name__}")
    if action.ndim != 2 or action.shape[-1] != ACTION_DIM or (batch is not None and action.shape[0] != batch):
        want = f"({'B' if batch is None else batch}, {ACTION_DIM})"
        raise ValueError(
            f"action must have shape {want} (dh, dw, width, r, g, b per canvas), got {tuple(action.shape)}"
        )
    if not action.is_floating_point():
        raise ValueError(f"action must be a floating-point tensor in [0, 1], got dtype {action.dtype}")
    if not torch.isfinite(action).all():
        raise ValueError("action holds NaN or infinite values")


class ActionDecoder:
    """Maps actions in ``[0, 1]^6`` to strokes: ``(dh, dw, width, r, g, b)``.

    Out-of-range actions are clamped into [0, 1]; NaN or infinite actions raise ``ValueError``.
    """

    def __init__(self, canvas_size: int, max_move: float, width_range: tuple[float, float]):
        self.canvas_size = canvas_size
        self.max_move = float(max_move)
        if not self.max_move > 0:
            raise ValueError(f"max_move must be > 0 pixels, got {max_move}")
        self.w_min, self.w_max = (float(w) for w in width_range)
        if not 0 < self.w_min <= self.w_max:
            raise ValueError(f"width_range must satisfy 0 < min <= max, got {width_range}")

    def __call__(self, position: Tensor, action: Tensor, extent: int | None = None):
        """``(p0, p1, width, color)`` for brushes at ``position`` (``(B, 2)``) taking ``action``."""
        # Under torch.compile the check would split the graph (a data-dependent branch, ~20 % of
        # the compiled step's speed): make_env(compile=True) runs check_action before the compiled
        # call instead.
        if not torch.compiler.is_compiling():
            check_action(action)
        a = action.clamp(0.0, 1.0)
        limit = (extent or self.canvas_size) - 1
        p1 = (position + (2.0 * a[:, :2] - 1.0) * self.max_move).clamp(0.0, limit)
        width = self.w_min + a[:, 2] * (self.w_max - self.w_min)
        return position, p1, width, a[:, 3:6]


@functools.lru_cache(maxsize=4)
def _builtin_bank(patch_size: int, n_patches: int, seed: int) -> PatchBank:
    # Cached: vectorised Gymnasium envs build many identical envs, and decoding the built-in
    # photographs dominates their construction time. Banks are never modified in place.
    return PatchBank.build(ImageSource.builtin().split()[0], n_patches, patch_size=patch_size, seed=seed)


#: The six orders of the colour channels (:attr:`PaintSim.augment` draws one per patch).
CHANNEL_ORDERS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))


def dihedral_indices(size: int) -> Tensor:
    """Flat pixel indices ``(8, size * size)`` of the square's eight symmetries (identity first):
    ``patch.flatten(-2)[..., idx[g]]`` is the patch rotated by ``g % 4`` quarter turns, mirrored
    left-right first when ``g >= 4``."""
    grid = torch.arange(size * size).reshape(size, size)
    maps = []
    for mirror in (False, True):
        base = grid.flip(1) if mirror else grid
        maps += [torch.rot90(base, k, (0, 1)).reshape(-1) for k in range(4)]
    return torch.stack(maps)


def augment_patches(patches: Tensor, pixels: Tensor, channels: Tensor) -> Tensor:
    """Patches ``(n, 3, S, S)`` with each one's pixels and channels reordered.

    Args:
        patches: images ``(n, 3, S, S)``.
        pixels: flat pixel orders ``(n, S * S)`` (rows of :func:`dihedral_indices`).
        channels: channel orders ``(n, 3)`` (rows of :data:`CHANNEL_ORDERS`).
    """
    n, c, s, _ = patches.shape
    flat = patches.reshape(n, c, s * s).gather(2, pixels[:, None, :].expand(n, c, s * s))
    return flat.gather(1, channels[:, :, None].expand(n, c, s * s)).reshape(n, c, s, s)


def make_bank(references, canvas_size: int, n_patches: int = 4096, seed: int | None = None) -> PatchBank:
    """The reference :class:`PatchBank` of an env from a bank, a source, ``"builtin"`` or a path."""
    if isinstance(references, PatchBank):
        bank = references
    elif isinstance(references, ImageSource):
        bank = PatchBank.build(references, n_patches, patch_size=canvas_size, seed=seed or 0)
    elif isinstance(references, str) and references == "builtin":
        bank = _builtin_bank(canvas_size, n_patches, seed or 0)
    else:
        source = ImageSource.from_spec(references)
        bank = PatchBank.build(source, n_patches, patch_size=canvas_size, seed=seed or 0)
    if bank.patch_size != canvas_size:
        raise ValueError(f"the reference patches are {bank.patch_size} px but canvas_size is {canvas_size}")
    return bank


class PaintSim:
    """The painting simulation on plain tensors: start states and the stroke step.

    Stateless: the episode state is a dict of tensors (:data:`STATE_KEYS`) that the caller keeps,
    and randomness comes from the ``torch.Generator`` the caller passes. :class:`PaintingEnv` and
    :class:`paint_rl.envs.gym_env.PaintGymEnv` both run on it; the arguments are those of
    :class:`PaintingEnv`.
    """

    def __init__(
        self,
        *,
        canvas_size: int = 41,
        max_move: float | None = None,
        width_range: tuple[float, float] = (1.0, 12.0),
        alpha: float = 1.0,
        max_steps: int = 50,
        t_min: int = 5,
        critic_condition: bool = False,
        start: Literal["blank", "image"] = "blank",
        references: PatchBank | ImageSource | str = "builtin",
        n_patches: int = 4096,
        brush: str | Brush = "round",
        augment: bool = False,
        device: torch.device | str = "cpu",
        seed: int | None = None,
    ):
        if start not in ("blank", "image"):
            raise ValueError(f"start must be 'blank' or 'image', got {start!r}")
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must lie in (0, 1], got {alpha}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if t_min < 0:
            raise ValueError(f"t_min must be >= 0, got {t_min}")
        if canvas_size < 3:
            raise ValueError(f"canvas_size must be >= 3, got {canvas_size}")
        self.device = torch.device(device)
        self.canvas_size = int(canvas_size)
        self.decoder = ActionDecoder(
            canvas_size, canvas_size // 2 if max_move is None else max_move, width_range
        )
        self.alpha = float(alpha)
        self.max_steps = int(max_steps)
        self.t_min = int(t_min)
        self.critic_condition = bool(critic_condition)
        self.start = start
        self.brush = get_brush(brush)
        self.bank = make_bank(references, self.canvas_size, n_patches, seed)
        self._patches = self.bank.patches.to(self.device)
        self._image_ids = self.bank.image_ids.to(self.device)
        self._multi_image = self._image_ids.unique().numel() > 1
        self.augment = bool(augment)
        self._dihedral = dihedral_indices(self.canvas_size).to(self.device)
        self._channels = torch.tensor(CHANNEL_ORDERS, device=self.device)
        if start == "image" and not self._multi_image:
            log.warning(
                "start='image' with references from one image: start canvases come from the same image"
            )

    # ------------------------------------------------------------------ sampling
    def _sample_index(self, n: int, rng: torch.Generator) -> Tensor:
        return torch.randint(len(self.bank), (n,), generator=rng, device=self.device)

    def _other_image_index(self, index: Tensor, rng: torch.Generator) -> Tensor:
        other = self._sample_index(index.numel(), rng)
        if self._multi_image:
            # Fixed number of redraws (no data-dependent loop, so no device sync); the chance that
            # a patch of the target's own image survives all of them is negligible.
            for _ in range(16):
                same = self._image_ids[other] == self._image_ids[index]
                other = torch.where(same, self._sample_index(index.numel(), rng), other)
        return other

    def _patch(self, index: Tensor, rng: torch.Generator) -> Tensor:
        patch = self._patches[index].float().div_(255.0)
        if not self.augment:
            return patch
        n = index.numel()
        d = torch.randint(8, (n,), generator=rng, device=self.device)
        c = torch.randint(len(CHANNEL_ORDERS), (n,), generator=rng, device=self.device)
        return augment_patches(patch, self._dihedral[d], self._channels[c])

    def _start_canvas(self, index: Tensor, target: Tensor, rng: torch.Generator) -> Tensor:
        if self.start == "blank":
            return torch.ones_like(target)
        return self._patch(self._other_image_index(index, rng), rng)

    def _sample_episode(self, n: int, rng: torch.Generator) -> tuple[Tensor, Tensor]:
        """Targets and start canvases with a non-zero initial loss (redrawn a few times if needed)."""
        index = self._sample_index(n, rng)
        target = self._patch(index, rng)
        canvas = self._start_canvas(index, target, rng)
        for _ in range(8):
            flat = l2_loss(canvas, target)[:, 0] <= MIN_INITIAL_LOSS
            if not flat.any():
                break
            index = torch.where(flat, self._sample_index(n, rng), index)
            target = torch.where(flat[:, None, None, None], self._patch(index, rng), target)
            canvas = torch.where(flat[:, None, None, None], self._start_canvas(index, target, rng), canvas)
        return target, canvas

    def _image_input(self, value, n: int, name: str) -> Tensor:
        """A given target or canvas as float32 ``(n, 3, S, S)`` in [0, 1].

        Integer images (uint8 0-255) are refused rather than guessed at, and so are values outside
        [0, 1] by more than :data:`IMAGE_TOLERANCE` (a float image on 0-255); float64 is converted.
        """
        s = self.canvas_size
        value = torch.as_tensor(value)
        if not value.is_floating_point():
            raise ValueError(
                f"{name} must be a floating-point image in [0, 1], got dtype {value.dtype} "
                "(divide 8-bit images by 255)"
            )
        value = value.to(device=self.device, dtype=torch.float32)
        if value.shape != (n, 3, s, s):
            raise ValueError(f"{name} must have shape {(n, 3, s, s)}, got {tuple(value.shape)}")
        if not torch.isfinite(value).all():
            raise ValueError(f"{name} holds NaN or infinite values")
        lo, hi = float(value.min()), float(value.max())
        if lo < -IMAGE_TOLERANCE or hi > 1.0 + IMAGE_TOLERANCE:
            raise ValueError(f"{name} values lie in [{lo:g}, {hi:g}], expected [0, 1]")
        return value.clamp(0.0, 1.0)

    def initial_state(
        self,
        n: int,
        rng: torch.Generator,
        *,
        target: Tensor | None = None,
        canvas: Tensor | None = None,
        position: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """Start states of ``n`` episodes: sampled, or from a given ``target`` (and ``canvas``, ``position``).

        A given target keeps its start canvas (``canvas``, or one drawn by the start mode) even when
        the two are equal: its ``initial_loss`` is then zero and the rewards are divided by
        :data:`MIN_INITIAL_LOSS` instead.
        """
        s = self.canvas_size
        if target is None:
            if canvas is not None:
                raise ValueError("a start canvas needs a target")
            target, canvas = self._sample_episode(n, rng)
        else:
            target = self._image_input(target, n, "target")
            if canvas is None:
                canvas = self._start_canvas(self._sample_index(n, rng), target, rng)
            else:
                canvas = self._image_input(canvas, n, "canvas")
        if position is None:
            position = torch.rand((n, 2), generator=rng, device=self.device) * (s - 1)
        else:
            position = torch.as_tensor(position, device=self.device, dtype=torch.float32)
            if position.shape != (n, 2) or not torch.isfinite(position).all():
                raise ValueError(f"position must be a finite ({n}, 2) tensor, got {tuple(position.shape)}")
            position = position.clamp(0.0, s - 1)
        loss = l2_loss(canvas, target)
        return {
            "canvas": canvas,
            "target": target,
            "position": position,
            "step_count": torch.zeros((n, 1), dtype=torch.int64, device=self.device),
            "initial_loss": loss,
            "loss": loss.clone(),
        }

    # ------------------------------------------------------------------ dynamics
    def step(self, state: Mapping[str, Tensor], action: Tensor) -> dict[str, Tensor]:
        """One stroke per episode: the next state plus ``reward``, ``terminated`` and ``truncated``."""
        target, initial = state["target"], state["initial_loss"]
        p0, p1, width, color = self.decoder(state["position"], action)
        canvas = render_strokes(state["canvas"], p0, p1, width, color, self.alpha, brush=self.brush)
        loss = l2_loss(canvas, target)
        reward = (state["loss"] - loss) / initial.clamp_min(MIN_INITIAL_LOSS)
        step_count = state["step_count"] + 1
        truncated = step_count >= self.max_steps
        if self.critic_condition:
            # r_t < 0 for t >= t_min, where r_t is the reward of the t-th stroke (t = step_count).
            terminated = (reward < 0) & (step_count >= self.t_min)
        else:
            terminated = torch.zeros_like(truncated)
        return {
            "canvas": canvas,
            "target": target,
            "position": p1,
            "step_count": step_count,
            "initial_loss": initial,
            "loss": loss,
            "reward": reward,
            "terminated": terminated,
            "truncated": truncated,
        }
