"""``PaintingEnv``: the paper's simplified simulated painting environment, batched, in TorchRL."""

from __future__ import annotations

import logging
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv

from paint_rl.brushes import Brush, get_brush
from paint_rl.data import ImageSource, PatchBank
from paint_rl.render import render_strokes

log = logging.getLogger(__name__)

__all__ = ["ActionDecoder", "PaintingEnv", "l2_loss", "make_env"]

#: Initial losses at or under this are treated as "nothing to paint" (the sampler avoids them and the
#: reward's denominator never goes below it).
MIN_INITIAL_LOSS = 1e-4


def l2_loss(canvas: Tensor, target: Tensor) -> Tensor:
    """Paper Eq. 3: the mean over channels and pixels of the squared difference, ``(B, 1)``, on [0, 1]."""
    diff = (canvas - target).flatten(1)
    return torch.linalg.vector_norm(diff, dim=1, keepdim=True).square_().div_(diff.shape[1])


class ActionDecoder:
    """Maps actions in ``[0, 1]^6`` to strokes: ``(dh, dw, width, r, g, b)``.

    Out-of-range actions are clamped into [0, 1]; NaN or infinite actions raise ``ValueError``.
    """

    def __init__(self, canvas_size: int, max_move: float, width_range: tuple[float, float]):
        self.canvas_size = canvas_size
        self.max_move = float(max_move)
        self.w_min, self.w_max = (float(w) for w in width_range)
        if not 0 < self.w_min <= self.w_max:
            raise ValueError(f"width_range must satisfy 0 < min <= max, got {width_range}")

    def __call__(self, position: Tensor, action: Tensor, extent: int | None = None):
        """``(p0, p1, width, color)`` for brushes at ``position`` (``(B, 2)``) taking ``action``."""
        if not torch.isfinite(action).all():
            raise ValueError("action holds NaN or infinite values")
        a = action.clamp(0.0, 1.0)
        limit = (extent or self.canvas_size) - 1
        p1 = (position + (2.0 * a[:, :2] - 1.0) * self.max_move).clamp(0.0, limit)
        width = self.w_min + a[:, 2] * (self.w_max - self.w_min)
        return position, p1, width, a[:, 3:6]


class PaintingEnv(EnvBase):
    """A batch of painting canvases: each step paints one stroke towards a reference image.

    **Description.** LPaintB's simplified simulated painting environment (SSPE). Each of the ``B``
    batch elements holds a canvas, a target (the reference patch), a brush position and a step
    counter. An action draws a stroke from the brush position to a new one; the reward is the
    fraction of the initial L2 distance to the target removed by that stroke.

    **Action space.** ``Bounded(0, 1, (B, 6))``: ``(dh, dw, width, r, g, b)``.
    ``dh, dw`` move the brush by ``(2a - 1) * max_move`` pixels (clamped into the canvas);
    ``width`` maps to a diameter ``w_min + a * (w_max - w_min)``; ``r, g, b`` is the colour. The
    stroke is an anti-aliased round-capped segment composited with opacity ``alpha``. Actions
    outside [0, 1] are clamped; NaN or infinite actions raise ``ValueError``.

    **Observation (state) keys.** ``canvas`` and ``target`` ``(B, 3, S, S)`` in [0, 1];
    ``position`` ``(B, 2)`` in pixels, ``(row, col)``; ``step_count`` ``(B, 1)`` int64;
    ``initial_loss`` and ``loss`` ``(B, 1)``, the L2 (Eq. 3) of the start and current canvas. The
    policy's pixels come from :class:`paint_rl.transforms.PaintObservation` (see :func:`make_env`).

    **Reward.** ``r_t = (L(s_{t-1}, s*) - L(s_t, s*)) / L(s_0, s*)`` with ``L`` the mean squared
    difference; an episode's rewards sum to ``(L_0 - L_T) / L_0``.

    **Starting state.** ``start="blank"``: a white canvas; ``start="image"``: a patch of another
    image (the paper's Benchmark 1). The target is a random patch of the reference bank; patches
    whose ``L(s_0, s*)`` is under ``MIN_INITIAL_LOSS`` are redrawn. The brush starts at a uniform
    random position. ``reset(td, set_state=True)`` takes ``target`` (and optionally ``canvas`` and
    ``position``) from ``td`` instead, for fixed benchmark sets.

    **Episode end.** Truncated after ``max_steps`` strokes. With ``critic_condition=True``, also
    terminated when a stroke's reward is negative once ``t_min`` strokes have been painted (the
    paper's critic condition).

    Args:
        batch_size: number of canvases ``B`` (an int or a 1-element shape).
        canvas_size: canvas side ``S`` in pixels (the reference patch size).
        max_move: largest brush displacement per step in pixels (default ``S // 2``).
        width_range: ``(w_min, w_max)`` stroke diameters in pixels.
        alpha: stroke opacity in (0, 1].
        max_steps: strokes per episode.
        t_min: strokes before the critic condition may end an episode.
        critic_condition: end episodes on a negative reward after ``t_min`` strokes.
        start: ``"blank"`` or ``"image"``.
        references: a :class:`~paint_rl.data.PatchBank`, an :class:`~paint_rl.data.ImageSource`,
            ``"builtin"`` (scikit-image's photos minus the held-out ones) or a folder/file path.
        n_patches: patches cut when ``references`` is not a bank.
        brush: brush name or instance (:mod:`paint_rl.brushes`).
        device: torch device of every tensor.
        seed: seed of the env's ``torch.Generator`` (and of the patch bank when built here).

    Version history: ``v0``, first version.
    """

    _supports_set_state = True

    def __init__(
        self,
        batch_size: int | tuple[int] | torch.Size = 1,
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
        device: torch.device | str = "cpu",
        seed: int | None = None,
    ):
        if isinstance(batch_size, int):
            batch_size = (batch_size,)
        batch_size = torch.Size(batch_size)
        if len(batch_size) != 1 or batch_size[0] < 1:
            raise ValueError(f"PaintingEnv needs a 1-D batch_size with B >= 1, got {tuple(batch_size)}")
        if start not in ("blank", "image"):
            raise ValueError(f"start must be 'blank' or 'image', got {start!r}")
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must lie in (0, 1], got {alpha}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if canvas_size < 3:
            raise ValueError(f"canvas_size must be >= 3, got {canvas_size}")
        super().__init__(device=device, batch_size=batch_size)
        self.canvas_size = canvas_size
        self.decoder = ActionDecoder(
            canvas_size, canvas_size // 2 if max_move is None else max_move, width_range
        )
        self.alpha = float(alpha)
        self.max_steps = int(max_steps)
        self.t_min = int(t_min)
        self.critic_condition = bool(critic_condition)
        self.start = start
        self.brush = get_brush(brush)
        self.bank = self._make_bank(references, n_patches, seed)
        self._patches = self.bank.patches.to(self.device)
        self._image_ids = self.bank.image_ids.to(self.device)
        self._multi_image = self._image_ids.unique().numel() > 1
        self.rng = torch.Generator(device=self.device)
        self.rng.manual_seed(0 if seed is None else seed)
        self._make_specs()

    def _make_bank(self, references, n_patches: int, seed: int | None) -> PatchBank:
        if isinstance(references, PatchBank):
            bank = references
        else:
            if isinstance(references, ImageSource):
                source = references
            elif str(references) == "builtin":
                source = ImageSource.builtin().split()[0]
            else:
                source = ImageSource.from_spec(references)
            bank = PatchBank.build(source, n_patches, patch_size=self.canvas_size, seed=seed or 0)
        if bank.patch_size != self.canvas_size:
            raise ValueError(
                f"the reference patches are {bank.patch_size} px but canvas_size is {self.canvas_size}"
            )
        return bank

    def _make_specs(self) -> None:
        b, s = self.batch_size[0], self.canvas_size
        image = Bounded(0.0, 1.0, shape=(b, 3, s, s), device=self.device)
        self.observation_spec = Composite(
            canvas=image,
            target=image.clone(),
            position=Bounded(0.0, float(s - 1), shape=(b, 2), device=self.device),
            step_count=Bounded(0, self.max_steps, shape=(b, 1), dtype=torch.int64, device=self.device),
            initial_loss=Unbounded(shape=(b, 1), device=self.device),
            loss=Unbounded(shape=(b, 1), device=self.device),
            shape=self.batch_size,
            device=self.device,
        )
        self.action_spec = Bounded(0.0, 1.0, shape=(b, 6), device=self.device)
        self.reward_spec = Unbounded(shape=(b, 1), device=self.device)
        done = Categorical(2, shape=(b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=done,
            terminated=done.clone(),
            truncated=done.clone(),
            shape=self.batch_size,
            device=self.device,
        )

    # ------------------------------------------------------------------ sampling
    def _sample_index(self, n: int) -> Tensor:
        return torch.randint(len(self.bank), (n,), generator=self.rng, device=self.device)

    def _other_image_index(self, index: Tensor) -> Tensor:
        other = self._sample_index(index.numel())
        if self._multi_image:
            for _ in range(16):
                same = self._image_ids[other] == self._image_ids[index]
                other = torch.where(same, self._sample_index(index.numel()), other)
        return other

    def _patch(self, index: Tensor) -> Tensor:
        return self._patches[index].float().div_(255.0)

    def _sample_episode(self, n: int) -> tuple[Tensor, Tensor]:
        """Targets and start canvases with a non-zero initial loss (redrawn a few times if needed)."""
        index = self._sample_index(n)
        target = self._patch(index)
        canvas = self._start_canvas(index, target)
        for _ in range(8):
            flat = l2_loss(canvas, target)[:, 0] <= MIN_INITIAL_LOSS
            if not flat.any():
                break
            index = torch.where(flat, self._sample_index(n), index)
            target = self._patch(index)
            canvas = torch.where(flat[:, None, None, None], self._start_canvas(index, target), canvas)
        return target, canvas

    def _start_canvas(self, index: Tensor, target: Tensor) -> Tensor:
        if self.start == "blank":
            return torch.ones_like(target)
        return self._patch(self._other_image_index(index))

    # ------------------------------------------------------------------ EnvBase hooks
    def _reset(self, tensordict: TensorDictBase | None, set_state: bool = False, **kwargs) -> TensorDictBase:
        b, s = self.batch_size[0], self.canvas_size
        if set_state:
            if tensordict is None or "target" not in tensordict:
                raise ValueError("reset(td, set_state=True) needs a 'target' entry in td")
            target = tensordict["target"].to(self.device).clamp(0.0, 1.0)
            if "canvas" in tensordict:
                canvas = tensordict["canvas"].to(self.device).clamp(0.0, 1.0)
            else:
                canvas = self._start_canvas(self._sample_index(b), target)
        else:
            target, canvas = self._sample_episode(b)
        if set_state and "position" in tensordict:
            position = tensordict["position"].to(self.device).clamp(0.0, s - 1)
        else:
            position = torch.rand((b, 2), generator=self.rng, device=self.device) * (s - 1)
        step_count = torch.zeros((b, 1), dtype=torch.int64, device=self.device)
        loss = l2_loss(canvas, target)
        state = {
            "canvas": canvas,
            "target": target,
            "position": position,
            "step_count": step_count,
            "initial_loss": loss,
            "loss": loss.clone(),
        }
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is not None and not bool(reset.all()):
            mask = reset.reshape(b)
            for key, value in state.items():
                old = tensordict.get(key, None)
                if old is not None:
                    m = mask.view(b, *([1] * (value.ndim - 1)))
                    state[key] = torch.where(m, value, old.to(value.dtype))
        falses = torch.zeros((b, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {**state, "done": falses, "terminated": falses.clone(), "truncated": falses.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        canvas = tensordict["canvas"]
        target = tensordict["target"]
        initial = tensordict["initial_loss"]
        p0, p1, width, color = self.decoder(tensordict["position"], tensordict["action"])
        new_canvas = render_strokes(canvas, p0, p1, width, color, self.alpha, brush=self.brush)
        before = tensordict["loss"]  # carried state: L(s_{t-1}, s*)
        after = l2_loss(new_canvas, target)
        reward = (before - after) / initial.clamp_min(MIN_INITIAL_LOSS)
        step_count = tensordict["step_count"] + 1
        truncated = step_count >= self.max_steps
        terminated = (
            (reward < 0) & (step_count > self.t_min) if self.critic_condition else torch.zeros_like(truncated)
        )
        return TensorDict(
            {
                "canvas": new_canvas,
                "target": target,
                "position": p1,
                "step_count": step_count,
                "initial_loss": initial,
                "loss": after,
                "reward": reward,
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(0 if seed is None else int(seed))


def make_env(
    batch_size: int = 1,
    *,
    layout: str = "stacked",
    obs_size: int = 41,
    **env_kwargs,
) -> TransformedEnv:
    """A :class:`PaintingEnv` with the observation transform: the env the agents train on.

    The policy reads ``"observation"`` (``(B, 12, 41, 41)`` stacked or ``(B, 3, 82, 82)`` tiled).
    """
    from paint_rl.transforms import PaintObservation

    return TransformedEnv(
        PaintingEnv(batch_size, **env_kwargs), PaintObservation(layout=layout, size=obs_size)
    )
