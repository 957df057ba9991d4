"""``PaintingEnv``: the paper's simplified simulated painting environment, batched, in TorchRL.

The simulation itself (episode sampling, the stroke step, the reward and the end conditions) lives
in :class:`paint_rl.envs.sim.PaintSim`, on plain tensors, so that the TorchRL env and the
Gymnasium env (:mod:`paint_rl.envs.gym_env`) run the same code.
"""

from __future__ import annotations

import logging

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv

from paint_rl.envs.sim import PaintSim, check_action

log = logging.getLogger(__name__)

__all__ = ["COMPILE_WARMUP", "CheckedEnv", "PaintingEnv", "make_env"]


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
    policy's pixels come from :class:`paint_rl.envs.transforms.PaintObservation` (see :func:`make_env`).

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
        references: a :class:`~paint_rl.envs.data.PatchBank`, an :class:`~paint_rl.envs.data.ImageSource`,
            ``"builtin"`` (scikit-image's photos minus the held-out ones) or a folder/file path.
        n_patches: patches cut when ``references`` is not a bank.
        brush: brush name or instance (:mod:`paint_rl.render.brushes`).
        augment: give every sampled target and start patch one of the square's eight symmetries
            and one of the six orders of its colour channels, drawn at random (48 variants of
            each patch, for training; given targets are never changed).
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
        action = tensordict["action"]
        if not torch.compiler.is_compiling():  # make_env(compile=True) checks before the compiled call
            check_action(action, self.batch_size[0])
        if action.dtype != torch.float32:  # float64 (numpy's default) and half precision: converted
            action = action.to(torch.float32)
        out = self.sim.step(tensordict, action)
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
    from paint_rl.envs.transforms import PaintObservation

    env = CheckedEnv(PaintingEnv(batch_size, **env_kwargs), PaintObservation(layout=layout, size=obs_size))
    if compile:
        env.compile(warmup=COMPILE_WARMUP, dynamic=False)
        env.check_before_step = True
    return env


class CheckedEnv(TransformedEnv):
    """The env of :func:`make_env`: actions are checked eagerly before ``step_and_maybe_reset``.

    With ``compile=True`` that method runs a compiled graph; a NaN check inside it would be a
    data-dependent branch that splits the graph, so the check stands here, in front of it (the
    decoder skips its own check while being traced).
    """

    #: Set by ``make_env(compile=True)``; eagerly, ``PaintingEnv._step`` checks the actions itself.
    check_before_step = False

    def step_and_maybe_reset(self, tensordict: TensorDictBase):
        if self.check_before_step:
            check_action(tensordict.get(self.action_key), self.batch_size[0])
        return super().step_and_maybe_reset(tensordict)


#: Eager ``step_and_maybe_reset`` calls before compiling (the first calls' tensordict layout differs).
COMPILE_WARMUP = 3
