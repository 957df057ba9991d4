"""``PaintingEnv``: the paper's simplified simulated painting environment, batched, in TorchRL.

The simulation itself (episode sampling, the stroke step, the reward and the end conditions) lives
in :class:`PaintSim`, on plain tensors, so that the TorchRL env and the Gymnasium env
(:mod:`paint_rl.gym_env`) run the same code.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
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

__all__ = [
    "COMPILE_WARMUP",
    "MIN_INITIAL_LOSS",
    "ActionDecoder",
    "PaintSim",
    "PaintingEnv",
    "check_action",
    "l2_loss",
    "make_env",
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


def check_action(action: Tensor) -> None:
    """Raise ``ValueError`` if ``action`` holds NaN or infinite values."""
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
    :class:`paint_rl.gym_env.PaintGymEnv` both run on it; the arguments are those of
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

    def _patch(self, index: Tensor) -> Tensor:
        return self._patches[index].float().div_(255.0)

    def _start_canvas(self, index: Tensor, target: Tensor, rng: torch.Generator) -> Tensor:
        if self.start == "blank":
            return torch.ones_like(target)
        return self._patch(self._other_image_index(index, rng))

    def _sample_episode(self, n: int, rng: torch.Generator) -> tuple[Tensor, Tensor]:
        """Targets and start canvases with a non-zero initial loss (redrawn a few times if needed)."""
        index = self._sample_index(n, rng)
        target = self._patch(index)
        canvas = self._start_canvas(index, target, rng)
        for _ in range(8):
            flat = l2_loss(canvas, target)[:, 0] <= MIN_INITIAL_LOSS
            if not flat.any():
                break
            index = torch.where(flat, self._sample_index(n, rng), index)
            target = torch.where(flat[:, None, None, None], self._patch(index), target)
            canvas = torch.where(flat[:, None, None, None], self._start_canvas(index, target, rng), canvas)
        return target, canvas

    def _image_input(self, value, n: int, name: str) -> Tensor:
        s = self.canvas_size
        value = torch.as_tensor(value, device=self.device, dtype=torch.float32)
        if value.shape != (n, 3, s, s):
            raise ValueError(f"{name} must have shape {(n, 3, s, s)}, got {tuple(value.shape)}")
        if not torch.isfinite(value).all():
            raise ValueError(f"{name} holds NaN or infinite values")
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


class PaintingEnv(EnvBase):
    """A batch of painting canvases: each step paints one stroke towards a reference image.

    **Description.** LPaintB's simplified simulated painting environment (SSPE). Each of the ``B``
    batch elements holds a canvas, a target (the reference patch), a brush position and a step
    counter. An action draws a stroke from the brush position to a new one; the reward is the
    fraction of the initial L2 distance to the target removed by that stroke. The full manual,
    with pictures, is ``docs/env.md``.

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
    difference; an episode's rewards sum to ``(L_0 - L_T) / L_0``. The denominator is never below
    :data:`MIN_INITIAL_LOSS`.

    **Starting state.** ``start="blank"``: a white canvas; ``start="image"``: a patch of another
    image (the paper's Benchmark 1). The target is a random patch of the reference bank; patches
    whose ``L(s_0, s*)`` is under ``MIN_INITIAL_LOSS`` are redrawn. The brush starts at a uniform
    random position. ``reset(td, set_state=True)`` takes ``target`` (and optionally ``canvas`` and
    ``position``) from ``td`` instead, for fixed benchmark sets. A ``"_reset"`` mask ``(B, 1)``
    resets only the selected rows.

    **Episode end.** Truncated after ``max_steps`` strokes. With ``critic_condition=True``, also
    terminated by the paper's critic condition: ``r_t < 0`` for ``t >= t_min``, where ``t`` counts
    the strokes painted so far including this one (with ``t_min = 5`` the fifth stroke is the first
    that can end an episode).

    Args:
        batch_size: number of canvases ``B`` (an int or a 1-element shape).
        canvas_size: canvas side ``S`` in pixels (the reference patch size).
        max_move: largest brush displacement per step in pixels (default ``S // 2``).
        width_range: ``(w_min, w_max)`` stroke diameters in pixels.
        alpha: stroke opacity in (0, 1].
        max_steps: strokes per episode.
        t_min: first stroke at which the critic condition may end an episode.
        critic_condition: end episodes on a negative reward from stroke ``t_min`` on.
        start: ``"blank"`` or ``"image"``.
        references: a :class:`~paint_rl.data.PatchBank`, an :class:`~paint_rl.data.ImageSource`,
            ``"builtin"`` (scikit-image's photos minus the held-out ones) or a folder/file path.
        n_patches: patches cut when ``references`` is not a bank.
        brush: brush name or instance (:mod:`paint_rl.brushes`).
        device: torch device of every tensor and of the generator.
        seed: seed of the env's ``torch.Generator`` (and of the patch bank when built here).

    Version history: ``v0``, first version.
    """

    _supports_set_state = True

    def __init__(
        self,
        batch_size: int | tuple[int] | torch.Size = 1,
        *,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        **sim_kwargs,
    ):
        if isinstance(batch_size, int):
            batch_size = (batch_size,)
        batch_size = torch.Size(batch_size)
        if len(batch_size) != 1 or batch_size[0] < 1:
            raise ValueError(f"PaintingEnv needs a 1-D batch_size with B >= 1, got {tuple(batch_size)}")
        super().__init__(device=device, batch_size=batch_size)
        self.sim = PaintSim(device=self.device, seed=seed, **sim_kwargs)
        self.rng = torch.Generator(device=self.device)
        self.rng.manual_seed(0 if seed is None else seed)
        self._make_specs()

    # Read-only views of the simulation's settings (the painter and the trainers read them).
    canvas_size = property(lambda self: self.sim.canvas_size)
    decoder = property(lambda self: self.sim.decoder)
    alpha = property(lambda self: self.sim.alpha)
    max_steps = property(lambda self: self.sim.max_steps)
    t_min = property(lambda self: self.sim.t_min)
    critic_condition = property(lambda self: self.sim.critic_condition)
    start = property(lambda self: self.sim.start)
    brush = property(lambda self: self.sim.brush)
    bank = property(lambda self: self.sim.bank)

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
        # The state travels in the tensordict, so it is declared as input too (as TorchRL's
        # Pendulum does); without it TransformedEnv drops a given state before reset(set_state=True).
        self.state_spec = self.observation_spec.clone()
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

    # ------------------------------------------------------------------ EnvBase hooks
    def _reset(self, tensordict: TensorDictBase | None, set_state: bool = False, **kwargs) -> TensorDictBase:
        b = self.batch_size[0]
        if set_state:
            if tensordict is None or "target" not in tensordict:
                raise ValueError("reset(td, set_state=True) needs a 'target' entry in td")
            state = self.sim.initial_state(
                b,
                self.rng,
                target=tensordict["target"],
                canvas=tensordict.get("canvas", None),
                position=tensordict.get("position", None),
            )
        else:
            state = self.sim.initial_state(b, self.rng)
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is not None and not bool(reset.all()):
            # Rows outside the mask keep the state they were given (when it is given at all:
            # TorchRL's auto-reset passes only "_reset" and merges the rows itself).
            mask = reset.to(self.device).reshape(b)
            for key, value in state.items():
                old = tensordict.get(key, None)
                if old is not None:
                    m = mask.view(b, *([1] * (value.ndim - 1)))
                    state[key] = torch.where(m, value, old.to(device=self.device, dtype=value.dtype))
        falses = torch.zeros((b, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {**state, "done": falses, "terminated": falses.clone(), "truncated": falses.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.sim.step(tensordict, tensordict["action"])
        out["done"] = out["terminated"] | out["truncated"]
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(0 if seed is None else int(seed))


def make_env(
    batch_size: int = 1,
    *,
    layout: str = "stacked",
    obs_size: int = 41,
    compile: bool = False,
    **env_kwargs,
) -> TransformedEnv:
    """A :class:`PaintingEnv` with the observation transform: the env the agents train on.

    The policy reads ``"observation"`` (``(B, 12, 41, 41)`` stacked or ``(B, 3, 82, 82)`` tiled).
    ``compile=True`` runs ``step_and_maybe_reset`` (step, observation, automatic resets: what
    collectors call) through ``torch.compile`` with TorchRL's ``EnvBase.compile``, after
    ``COMPILE_WARMUP`` eager calls; compiling takes some seconds per new shape and, on CPU, a C++
    compiler (docs/performance.md).
    """
    from paint_rl.transforms import PaintObservation

    env = TransformedEnv(
        PaintingEnv(batch_size, **env_kwargs), PaintObservation(layout=layout, size=obs_size)
    )
    if compile:
        env.compile(warmup=COMPILE_WARMUP, dynamic=False)
        # EnvBase.compile keeps the compiled function in this slot (TorchRL 0.15); the actions
        # are checked eagerly before it, so that the compiled graph has no data-dependent branch.
        compiled = env.__dict__["_compiled_step_and_maybe_reset"]

        def checked_step_and_maybe_reset(tensordict: TensorDictBase):
            check_action(tensordict.get(env.action_key))
            return compiled(tensordict)

        env.__dict__["_compiled_step_and_maybe_reset"] = checked_step_and_maybe_reset
    return env


#: Eager ``step_and_maybe_reset`` calls before compiling (the first calls' tensordict layout differs).
COMPILE_WARMUP = 3
