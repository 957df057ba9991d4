"""A greedy search painter: the non-learned baseline and expert.

At each step it samples ``K`` candidate strokes around the brush (uniform actions in
``[0, 1]^6``, decoded by the env's :class:`~paint_rl.envs.sim.ActionDecoder`) and keeps the one that
lowers the L2 loss most. A fraction of the candidates (half by default) gets its optimal colour:
the colour ``c`` minimising ``sum (x + a (c - x) - t)^2`` over the stroke's coverage ``a``
(``c = sum a (t - x + a x) / sum a^2``, the coverage-weighted mean target colour when the stroke
is opaque), the others keep their random colour.

For the default compositing (``canvas + a (colour - canvas)``) every candidate's loss change is
an exact closed form in a few pixel sums, obtained for all ``K`` candidates at once by two
batched matrix products over the coverage maps: the candidates are never composited. The chosen
stroke's gain is then measured by rendering it with :func:`paint_rl.render.raster.render_strokes` and
:func:`paint_rl.envs.sim.l2_loss`, the env's own code.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor

from paint_rl.envs.observation import build_observation
from paint_rl.envs.sim import ActionDecoder, l2_loss
from paint_rl.render.brushes import Brush, get_brush
from paint_rl.render.files import torch_save_atomic
from paint_rl.render.geometry import coverage_sums, least_squares_colour, loss_change, pixel_terms
from paint_rl.render.raster import render_strokes

log = logging.getLogger(__name__)

__all__ = ["GreedyPolicy", "greedy_actions", "write_expert_dataset"]


def _uses_default_composite(brush: Brush) -> bool:
    return type(brush).composite is Brush.composite


def _candidate_deltas(
    canvas: Tensor, target: Tensor, cover: Tensor, color: Tensor, optimal: Tensor, alpha: float
) -> tuple[Tensor, Tensor]:
    """Sum-of-squares change of each candidate and the colours used (optimal ones substituted).

    Args:
        canvas, target: ``(b, 3, H, W)``.
        cover: ``(b, k, H, W)`` coverage of the candidates.
        color: ``(b, k, 3)`` random colours.
        optimal: ``(k,)`` bool, candidates that get their optimal colour.
    """
    a = cover.flatten(2) * alpha if alpha != 1.0 else cover.flatten(2)  # (b, k, HW)
    p, q = coverage_sums(a, pixel_terms(canvas, target))  # sums of a*d, a*d*x; a^2, a^2 x, a^2 x^2
    c = torch.where(optimal[None, :, None] & (q[..., :1] > 0), least_squares_colour(p, q), color)
    return loss_change(p, q, c), c


@torch.no_grad()
def greedy_actions(
    canvas: Tensor,
    target: Tensor,
    position: Tensor,
    decoder: ActionDecoder,
    *,
    k: int = 64,
    generator: torch.Generator | None = None,
    brush: Brush | str | None = None,
    alpha: float = 1.0,
    color_fraction: float = 0.5,
    chunk: int = 8192,
) -> tuple[Tensor, Tensor]:
    """The best of ``k`` random strokes for each canvas of a batch.

    Args:
        canvas, target: ``(B, 3, S, S)`` in [0, 1] (square, the decoder's canvas size or any ``S``).
        position: ``(B, 2)`` brush positions in pixels.
        decoder: the env's action decoder (move range, width range).
        k: candidates per canvas.
        generator: the source of randomness (seeded by the caller).
        brush: brush instance or name (default: the round brush).
        alpha: stroke opacity.
        color_fraction: share of the candidates that get their optimal colour.
        chunk: at most this many candidates are held in memory at once.

    Returns:
        ``actions`` ``(B, 6)`` in [0, 1] and ``gains`` ``(B,)``: the decrease of the L2 loss
        (:func:`~paint_rl.envs.sim.l2_loss`, on [0, 1]) that the chosen stroke achieves.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if not 0.0 <= color_fraction <= 1.0:
        raise ValueError(f"color_fraction must lie in [0, 1], got {color_fraction}")
    brush = get_brush(brush)
    b, _, h, w = canvas.shape
    dev = canvas.device
    cand = torch.rand((b, k, 6), generator=generator, device=dev, dtype=canvas.dtype)
    optimal = torch.arange(k, device=dev) < round(k * color_fraction)
    rows = torch.arange(h, device=dev, dtype=canvas.dtype).view(1, h, 1)
    cols = torch.arange(w, device=dev, dtype=canvas.dtype).view(1, 1, w)
    fast = _uses_default_composite(brush)
    step = max(1, chunk // k)
    for lo in range(0, b, step):
        hi = min(b, lo + step)
        n = hi - lo
        pos = position[lo:hi].repeat_interleave(k, 0)
        p0, p1, width, _ = decoder(pos, cand[lo:hi].reshape(-1, 6), extent=h)
        cover = brush.coverage(p0, p1, width, rows, cols).view(n, k, h, w)
        if fast:
            delta, colors = _candidate_deltas(
                canvas[lo:hi], target[lo:hi], cover, cand[lo:hi, :, 3:6], optimal, alpha
            )
        else:  # a brush with its own compositing: paint every candidate
            _, colors = _candidate_deltas(
                canvas[lo:hi], target[lo:hi], cover, cand[lo:hi, :, 3:6], optimal, alpha
            )
            x = canvas[lo:hi].repeat_interleave(k, 0)
            new = brush.composite(x, cover.view(n * k, h, w), colors.reshape(-1, 3), alpha)
            t = target[lo:hi].repeat_interleave(k, 0)
            delta = (l2_loss(new, t) - l2_loss(x, t)).view(n, k)
        cand[lo:hi, :, 3:6] = colors
        cand[lo:hi, 0] = cand[lo:hi].gather(1, delta.argmin(1).view(n, 1, 1).expand(n, 1, 6))[:, 0]
    actions = cand[:, 0].contiguous()
    p0, p1, width, color = decoder(position, actions, extent=h)
    painted = render_strokes(canvas, p0, p1, width, color, alpha, brush=brush)
    gains = (l2_loss(canvas, target) - l2_loss(painted, target))[:, 0]
    return actions, gains


class GreedyPolicy(TensorDictModuleBase):
    """The greedy search as a TensorDict policy for :func:`paint_rl.envs.painting_env.make_env`.

    Reads ``canvas``, ``target`` and ``position`` (any leading batch dims) and writes ``action``
    (and, with ``gain_key``, the loss decrease of the chosen stroke).

    Args:
        decoder: the env's :class:`~paint_rl.envs.sim.ActionDecoder` (see :meth:`from_env`); the
            default env's when ``None`` (so that it can score on any default env, e.g. as the
            baseline row of an evaluation).
        k, color_fraction, brush, alpha: as in :func:`greedy_actions`.
        seed: seed of the policy's own ``torch.Generator``.
        device: device of the generator (the env's device).
        gain_key: optional output key for the gains ``(..., 1)``.
    """

    def __init__(
        self,
        decoder: ActionDecoder | None = None,
        *,
        k: int = 64,
        color_fraction: float = 0.5,
        brush: Brush | str | None = None,
        alpha: float = 1.0,
        seed: int = 0,
        device: torch.device | str = "cpu",
        gain_key: str | None = None,
    ):
        super().__init__()
        self.in_keys = ["canvas", "target", "position"]
        self.out_keys = ["action"] + ([gain_key] if gain_key else [])
        # the env's default decoder: 41 px canvas, moves up to 20 px, widths 1 to 12 px
        self.decoder = decoder if decoder is not None else ActionDecoder(41, 20, (1.0, 12.0))
        self.k, self.color_fraction, self.alpha = int(k), float(color_fraction), float(alpha)
        self.brush = get_brush(brush)
        self.gain_key = gain_key
        self.generator = torch.Generator(device=device)
        self.generator.manual_seed(seed)

    @classmethod
    def from_env(cls, env, **kwargs) -> GreedyPolicy:
        """A policy using ``env``'s decoder, brush, opacity and device (a ``PaintingEnv`` or a
        ``TransformedEnv`` around one)."""
        base = getattr(env, "base_env", env)
        kwargs.setdefault("brush", base.brush)
        kwargs.setdefault("alpha", base.alpha)
        kwargs.setdefault("device", base.device)
        return cls(base.decoder, **kwargs)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        canvas, target, position = (tensordict.get(key) for key in self.in_keys)
        batch = canvas.shape[:-3]
        actions, gains = greedy_actions(
            canvas.reshape(-1, *canvas.shape[-3:]),
            target.reshape(-1, *target.shape[-3:]),
            position.reshape(-1, 2),
            self.decoder,
            k=self.k,
            generator=self.generator,
            brush=self.brush,
            alpha=self.alpha,
            color_fraction=self.color_fraction,
        )
        tensordict.set("action", actions.reshape(*batch, 6))
        if self.gain_key:
            tensordict.set(self.gain_key, gains.reshape(*batch, 1))
        return tensordict


@torch.no_grad()
def write_expert_dataset(
    env,
    n_episodes: int,
    path: str | Path,
    *,
    k: int = 64,
    color_fraction: float = 0.5,
    seed: int = 0,
    stop_when_no_gain: bool = True,
    obs_dtype: torch.dtype = torch.float32,
) -> dict[str, Tensor]:
    """Roll the greedy painter out on ``env`` and save its ``(observation, action)`` pairs.

    An episode lasts until the env ends it (``max_steps``, or the critic condition) or, with
    ``stop_when_no_gain``, until the best candidate no longer lowers the loss (that stroke is not
    recorded: it is no expert move). Episodes are run ``B`` at a time (the env's batch size).

    The file (written atomically) is a ``torch.save`` dict of tensors, loadable with
    ``torch.load(path, weights_only=True)``: ``observation`` ``(N, *obs_shape)`` (``obs_dtype``),
    ``action`` ``(N, 6)``, ``reward`` ``(N,)`` (the env's reward of the step), ``episode`` and
    ``step`` ``(N,)`` int64.

    Args:
        env: a :func:`~paint_rl.envs.painting_env.make_env` env (its ``observation`` is recorded; a bare
            ``PaintingEnv`` gets stacked observations built with :func:`~paint_rl.envs.observation.build_observation`).
        n_episodes: episodes to record.
        path: output ``.pt`` file.
    """
    from torchrl.envs.utils import step_mdp

    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    base = getattr(env, "base_env", env)
    policy = GreedyPolicy.from_env(env, k=k, color_fraction=color_fraction, seed=seed, gain_key="greedy_gain")
    env.set_seed(seed)
    b = base.batch_size[0]
    out = {"observation": [], "action": [], "reward": [], "episode": [], "step": []}
    for first in range(0, n_episodes, b):
        take = min(b, n_episodes - first)
        td = env.reset()
        alive = torch.zeros(b, dtype=torch.bool, device=base.device)
        alive[:take] = True
        for t in range(base.max_steps):
            td = policy(td)
            if stop_when_no_gain:
                alive &= td["greedy_gain"][:, 0] > 0
            if not alive.any():
                break
            obs = td.get("observation", None)
            if obs is None:
                obs = build_observation(td["canvas"], td["target"], td["position"])
            td = env.step(td)
            out["observation"].append(obs[alive].to("cpu", obs_dtype))
            out["action"].append(td["action"][alive].cpu())
            out["reward"].append(td["next", "reward"][alive, 0].cpu())
            idx = torch.nonzero(alive)[:, 0].cpu()
            out["episode"].append(idx + first)
            out["step"].append(torch.full_like(idx, t))
            alive &= ~td["next", "done"][:, 0]
            td = step_mdp(td)
    data = {key: torch.cat(value) for key, value in out.items()}
    path = torch_save_atomic(data, path)
    log.info(
        "expert dataset: %d pairs from %d episodes (%.1f strokes per episode) -> %s",
        len(data["action"]),
        n_episodes,
        len(data["action"]) / n_episodes,
        path,
    )
    return data
