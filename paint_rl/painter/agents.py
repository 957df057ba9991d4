"""Agents of the runtime painter: who chooses the strokes of a batch of windows.

An agent receives a TensorDict of ``B`` windows, each seen as the env sees its canvas
(``canvas`` and ``target`` ``(B, 3, 41, 41)`` in [0, 1], brush ``position`` ``(B, 2)`` in window
pixels, ``step_count`` ``(B, 1)``), and returns ``actions`` ``(B, 6)`` in [0, 1] (decoded by the
env's :class:`~paint_rl.envs.sim.ActionDecoder`) and ``keep`` ``(B,)`` bool: ``False`` retires the
window without painting this step's stroke.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import torch
from torch import Tensor

from paint_rl.envs.observation import build_observation, observation_shape
from paint_rl.envs.sim import ActionDecoder
from paint_rl.render.brushes import Brush, get_brush

if TYPE_CHECKING:
    from tensordict import TensorDict

# tensordict, torchrl and omegaconf are imported where they are used, so that the default painter
# (the whole-image search, which needs none of them) starts without their import cost

log = logging.getLogger(__name__)

__all__ = ["AGENTS", "Agent", "GreedyAgent", "PolicyAgent", "RandomAgent", "make_agent"]


@runtime_checkable
class Agent(Protocol):
    """Chooses one stroke per window and says whether the window is worth painting on."""

    name: str

    def act(self, windows: TensorDict, decoder: ActionDecoder) -> tuple[Tensor, Tensor]: ...


class RandomAgent:
    """Uniform random actions; never stops a window (a speed baseline and a floor on quality)."""

    name = "random"

    def __init__(self, seed: int = 0, device: torch.device | str = "cpu"):
        from paint_rl.envs.policies import UniformPolicy

        self.policy = UniformPolicy(6, torch.Generator(device=device).manual_seed(seed))

    def act(self, windows: TensorDict, decoder: ActionDecoder) -> tuple[Tensor, Tensor]:
        from tensordict import TensorDict

        canvas = windows["canvas"]
        action = self.policy(TensorDict(batch_size=windows.batch_size, device=canvas.device))["action"]
        return action.to(canvas.dtype), torch.ones(
            windows.batch_size[0], dtype=torch.bool, device=canvas.device
        )


def keeps_gaining(gain: Tensor, ratio: float) -> Tensor:
    """The gain rule: which windows ``(B,)`` keep painting, given their chosen strokes' exact gains
    ``gain`` ``(B,)``: those whose stroke lowers the loss by at least ``ratio`` times the batch's
    mean gain (negative gains counted as 0), and by something."""
    return (gain > 0) & (gain >= float(ratio) * gain.clamp_min(0).mean())


def _check_ratio(ratio: float) -> float:
    if not float(ratio) >= 0:  # also refuses NaN
        raise ValueError(f"stop_ratio must be >= 0, got {ratio}")
    return float(ratio)


class GreedyAgent:
    """The greedy search in windows: :class:`~paint_rl.envs.greedy.GreedyPolicy` (the env's greedy
    policy) on the painter's windows; stops a window when its best candidate no longer lowers the
    window's loss, or, with ``stop_ratio > 0``, lowers it by less than ``stop_ratio`` times the
    batch's mean best gain (the policy's gain rule, :func:`keeps_gaining`; its windows declined at
    once are then not shunned). ``stop_ratio = 0`` (default) is the search as it was."""

    name = "greedy-window"

    def __init__(
        self,
        *,
        k: int = 64,
        color_fraction: float = 0.5,
        brush: str | Brush = "round",
        alpha: float = 1.0,
        stop_ratio: float = 0.0,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ):
        from paint_rl.envs.greedy import GreedyPolicy

        self.stop_ratio = _check_ratio(stop_ratio)
        self.decline_penalty = 1.0 if self.stop_ratio > 0 else None

        self.policy = GreedyPolicy(
            k=k,
            color_fraction=color_fraction,
            brush=brush,
            alpha=alpha,
            seed=seed,
            device=device,
            gain_key="gain",
        )

    def act(self, windows: TensorDict, decoder: ActionDecoder) -> tuple[Tensor, Tensor]:
        self.policy.decoder = decoder  # the painter's windows decode like the policy's env
        out = self.policy(windows.select("canvas", "target", "position"))
        return out["action"], keeps_gaining(out["gain"][..., 0], self.stop_ratio)


COLOR_MODES = ("policy", "optimal")

#: Run-time proposals of ``paint-rl paint`` and ``paint-rl table3`` (``--proposals``): the K with
#: the best benchmark score per second of the ones measured by ``bench/proposals.py``.
DEFAULT_PROPOSALS = 8

#: The proposals' spread: the actor's scale times this (``--temperature``). Chosen on validation
#: patches of the training images, never the benchmark sets (``bench/proposal_temperature.py``,
#: ``docs/search.md``): 3 scored better than 1 for the policies bundled before 2026-12-17 night; for
#: the one bundled then, 1 (its own spread) scored best of 0.5 to 3, with and without retries.
DEFAULT_TEMPERATURE = 1.0

#: How the proposals' ``K - 1`` samples are drawn (``--sampling``, here and in ``paint-rl evaluate``;
#: :func:`paint_rl.learn.search_bc.standard_noise`): ``"iid"`` or ``"orthogonal"`` (antithetic pairs
#: along orthonormal directions). Orthogonal since 2026-12-18 (session 16): on validation patches
#: (never the benchmark sets) it scored above independent samples at K = 8 on both start kinds of
#: both image sets, with and without retries, and level in the painter (``docs/search.md``).
DEFAULT_SAMPLING = "orthogonal"

#: Where no proposal lowers the loss, K fresh samples are scored again, up to this many times
#: (``--retries``). On the benchmarks, where a losing stroke ends the episode, 3 retries add 0.9
#: points to Benchmark 1 at K = 8 (temperature 1); in the painter they bought less than their time
#: on the sample under either stop rule, and nothing on Table 3 under the critic's
#: (``docs/search.md``, "Temperature 1 and retries"): off by default.
DEFAULT_RETRIES = 0

#: When the painter retires a window (``--stop``): ``"gain"``, once the stroke chosen (the best of
#: the proposals, or the policy's own action at ``K = 1``) would lower the window's loss by less
#: than ``stop_ratio`` times the mean gain of the strokes chosen in the same batch step (or not at
#: all): that stroke is not painted and the critic is never run. ``"critic"``: the paper's runtime
#: rule, once the critic predicts a negative return, the stroke painted whatever it does.
STOP_RULES = ("gain", "critic")
DEFAULT_STOP = "gain"

#: ``stop="gain"``: the share of the batch's mean gain a window's stroke must reach to be painted
#: (``--stop-ratio``; 0: any gain). Strokes well below what the other windows find are budget spent
#: where the error is not; the window is replaced by one drawn where the error is. Chosen on the
#: training images (astronaut, coffee, rocket; ``bench/stop_rule.py``), never the sample, Table 3 or
#: the benchmark sets: 0.1 is the knee. From 0 to 0.1, +1.6 points of cumulative reward on 400 x 400
#: crops with 1000 strokes at the same time, +1.7 dB at 451 x 300 with 20,000 strokes for 1.3x the
#: time; 0.5 adds 0.5 points and 1.4 dB more at 1.6 and 1.7x the time of 0.1 (``docs/painting.md``,
#: "When a window is retired").
DEFAULT_STOP_RATIO = 0.1


def optimal_colors(
    canvas: Tensor, target: Tensor, position: Tensor, action: Tensor, decoder: ActionDecoder
) -> Tensor:
    """The least-squares colour ``(B, 3)`` of each action's stroke over its window (round brush)."""
    from paint_rl.envs.greedy import _candidate_deltas

    h, w = canvas.shape[-2:]
    p0, p1, width, color = decoder(position, action, extent=h)  # windows are square
    rows = torch.arange(h, device=canvas.device, dtype=canvas.dtype).view(1, h, 1)
    cols = torch.arange(w, device=canvas.device, dtype=canvas.dtype).view(1, 1, w)
    cover = get_brush("round").coverage(p0, p1, width, rows, cols).unsqueeze(1)
    optimal = torch.ones(1, dtype=torch.bool, device=canvas.device)
    _, best = _candidate_deltas(canvas, target, cover, color.unsqueeze(1), optimal, 1.0)
    return best[:, 0]


class PolicyAgent:
    """A trained actor-critic (docs/design.md, section 6): the actor picks the stroke (or proposes
    ``K``, the best painted), and ``stop`` says when a window is retired.

    Args:
        actor: a TensorDict module reading ``"observation"`` and writing ``"action"`` ``(B, 6)``.
        critic: a TensorDict module reading ``"observation"`` and writing ``"state_value"``; without
            one, windows are only retired by the painter's ``window_steps``.
        layout: observation layout the policy was trained on (``"stacked"`` or ``"tiled"``).
        size: observation view size.
        sample: sample actions from the policy's distribution instead of its deterministic mode.
        color: ``"policy"``: the actor's colour; ``"optimal"``: the actor's stroke (path and width)
            painted in the colour that fits the target best under it (the least-squares colour of
            the window's target under the stroke's coverage, as the greedy painter computes it).
        proposals: learned search at run time. ``K = 1``: the policy's deterministic action (as
            ``color`` says). ``K > 1``: the policy's mean and ``K - 1`` samples of its Gaussian are
            scored exactly (one-step loss decrease of each window, the greedy search's closed forms,
            each in the colour ``color`` says: its own or its least-squares one) and the best is
            painted (:mod:`paint_rl.learn.search_bc`); ``sample`` is then ignored.
        temperature: the ``K - 1`` samples are drawn with the actor's scale times this.
        sampling: how they are drawn: ``"iid"`` or ``"orthogonal"``
            (:func:`paint_rl.learn.search_bc.standard_noise`).
        retries: learned search (``K > 1``): in windows where no proposal lowers the loss, ``K``
            fresh samples are scored again, up to this many times
            (:func:`paint_rl.learn.search_bc.retry_losing`).
        stop: ``"gain"``: a window is retired, its stroke not painted, as soon as that stroke
            (exactly scored) would lower the window's loss by less than ``stop_ratio`` times the
            mean gain of the batch's strokes, or not at all; the critic is not run. ``"critic"``
            (the paper's runtime rule): as soon as the critic predicts a negative return
            (``state_value < 0``), the stroke painted; without a critic, windows are then only
            retired by the painter's ``window_steps``.
        stop_ratio: see ``stop``; ``>= 0`` (0: any stroke that lowers the loss is painted).
        seed: seed of the proposals' ``torch.Generator``.
        brush, alpha: the stroke model the proposals are scored with (the training env's).
    """

    name = "policy"

    def __init__(
        self,
        actor,
        critic=None,
        *,
        layout: str = "stacked",
        size: int = 41,
        sample: bool = False,
        color: str = "policy",
        proposals: int = 1,
        temperature: float = 1.0,
        sampling: str = DEFAULT_SAMPLING,
        retries: int = 0,
        stop: str = DEFAULT_STOP,
        stop_ratio: float = DEFAULT_STOP_RATIO,
        seed: int = 0,
        brush: str | Brush = "round",
        alpha: float = 1.0,
        device: torch.device | str = "cpu",
    ):
        if stop not in STOP_RULES:
            raise ValueError(f"stop must be one of {STOP_RULES}, got {stop!r}")
        self.stop, self.stop_ratio = stop, _check_ratio(stop_ratio)
        # a window retired before its first stroke only had a bad start under the gain rule (the
        # brush starts at a randomly drawn pixel), not nothing to paint: the painter does not shun
        # its area (measured with uniform starts, before the error-drawn ones became the default)
        self.decline_penalty = 1.0 if stop == "gain" else None
        if int(retries) < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        self.retries = int(retries)
        if not float(temperature) > 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        self.temperature = float(temperature)
        from paint_rl.learn.search_bc import check_sampling

        self.sampling = check_sampling(sampling)
        if color not in COLOR_MODES:
            raise ValueError(f"color must be one of {COLOR_MODES}, got {color!r}")
        if int(proposals) < 1:
            raise ValueError(f"proposals must be >= 1, got {proposals}")
        self.actor, self.critic = actor, critic
        self.layout, self.size, self.sample, self.color = layout, size, sample, color
        self.proposals, self.brush, self.alpha = int(proposals), get_brush(brush), float(alpha)
        self.generator = torch.Generator(device=device).manual_seed(int(seed))
        self.options: dict = {}
        self.checkpoint: str | None = None  # set by from_checkpoint

    @torch.no_grad()
    def act(self, windows: TensorDict, decoder: ActionDecoder) -> tuple[Tensor, Tensor]:
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        obs = build_observation(
            windows["canvas"], windows["target"], windows["position"], size=self.size, layout=self.layout
        )

        def td() -> TensorDict:
            return TensorDict({"observation": obs}, batch_size=windows.batch_size, device=obs.device)

        if self.proposals > 1:
            action, gain = self._search(windows, obs, decoder)
        else:
            mode = ExplorationType.RANDOM if self.sample else ExplorationType.DETERMINISTIC
            with set_exploration_type(mode):
                action = self.actor(td())["action"]
            if self.color == "optimal":
                action = action.clone()
                action[:, 3:6] = optimal_colors(
                    windows["canvas"], windows["target"], windows["position"], action, decoder
                )
            gain = None
        if self.stop == "gain":
            if gain is None:  # K = 1: score the policy's own stroke, in the colour it will be painted
                from paint_rl.learn.search_bc import score_actions

                gain = score_actions(
                    windows["canvas"],
                    windows["target"],
                    windows["position"],
                    action[:, None],
                    decoder,
                    brush=self.brush,
                    alpha=self.alpha,
                    colors="own",
                )[0][:, 0]
            keep = keeps_gaining(gain, self.stop_ratio)
        elif self.critic is None:
            keep = torch.ones(obs.shape[0], dtype=torch.bool, device=obs.device)
        else:
            keep = self.critic(td())["state_value"].reshape(-1) >= 0
        return action, keep

    def _search(self, windows: TensorDict, obs: Tensor, decoder: ActionDecoder) -> tuple[Tensor, Tensor]:
        """The best of the policy's ``K`` proposals by their exact one-step loss decrease, and that
        decrease ``(B,)``."""
        from paint_rl.learn.search_bc import actor_params, best_of, retry_losing, score_proposals

        params = actor_params(self.actor, obs)

        def scored(rows: Tensor | None, fresh: bool) -> tuple[Tensor, Tensor]:
            pick = (lambda x: x) if rows is None else (lambda x: x[rows])
            return score_proposals(
                pick(params),
                pick(windows["canvas"]),
                pick(windows["target"]),
                pick(windows["position"]),
                self.proposals,
                decoder,
                generator=self.generator,
                temperature=self.temperature,
                sampling=self.sampling,
                fresh=fresh,  # a retry: K fresh samples, without the mean already scored
                brush=self.brush,
                alpha=self.alpha,
                colors="optimal" if self.color == "optimal" else "own",
            )[:2]

        gains, actions = scored(None, False)
        best, index = best_of(gains, actions)
        gain = gains.gather(1, index[:, None])[:, 0]
        if self.retries:
            best, gain = retry_losing(best, gain, lambda rows: scored(rows, True), self.retries)[:2]
        return best, gain

    def check(self, device: torch.device | str = "cpu") -> None:
        """Run the networks once on a dummy batch; raise ``ValueError`` if they do not fit the
        painter's observations and actions (e.g. a checkpoint of another config)."""
        from tensordict import TensorDict

        obs = torch.rand((2, *observation_shape(self.layout, self.size)), device=device)
        td = TensorDict({"observation": obs}, batch_size=[2], device=device)
        try:
            with torch.no_grad():
                action = self.actor(td.clone())["action"]
                value = None if self.critic is None else self.critic(td.clone())["state_value"]
        except Exception as exc:  # any failure here means the networks do not fit this painter
            raise ValueError(
                f"the policy does not accept {self.layout} observations of shape {tuple(obs.shape[1:])}: {exc}"
            ) from exc
        if tuple(action.shape) != (2, 6):
            raise ValueError(f"the policy writes actions of shape {tuple(action.shape[1:])}, expected (6,)")
        if value is not None and value.numel() != 2:
            raise ValueError(
                f"the critic writes state values of shape {tuple(value.shape[1:])}, expected (1,)"
            )

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path | None = None,
        *,
        device: torch.device | str = "cpu",
        sample: bool = False,
        color: str = "policy",
        proposals: int = 1,
        temperature: float = 1.0,
        sampling: str = DEFAULT_SAMPLING,
        retries: int = 0,
        stop: str = DEFAULT_STOP,
        stop_ratio: float = DEFAULT_STOP_RATIO,
        seed: int = 0,
    ):
        """Load a trained policy (default: the bundled one; ``"bundled"`` and ``"deterministic"`` name
        the shipped ones, :data:`paint_rl.train.checkpoint.POLICY_NAMES`) with
        ``paint_rl.train.checkpoint.load_policy``.

        The painter options the policy was trained with (``width_range``, ``max_move``, ``alpha``,
        ``brush``) are read from the checkpoint's config into :attr:`options`.

        Raises:
            ValueError: the file is missing or not a checkpoint, or the networks do not fit the
                painter.
        """
        from omegaconf import OmegaConf

        from paint_rl.train.checkpoint import BUNDLED_POLICY, load_policy, named_policy

        path = BUNDLED_POLICY if path is None else named_policy(path) or Path(path)
        if not path.exists():
            raise ValueError(f"{path}: no such checkpoint")
        try:
            actor, critic, cfg = load_policy(path)
        except ValueError:  # load_policy's own refusals already name the file
            raise
        except Exception as exc:  # torch.load, unpickling and config errors all mean "not a checkpoint"
            raise ValueError(
                f"{path}: not a usable paint_rl checkpoint ({type(exc).__name__}: {exc})"
            ) from exc
        layout = str(
            OmegaConf.select(cfg, "env.layout", default=OmegaConf.select(cfg, "layout", default="stacked"))
        )
        size = int(OmegaConf.select(cfg, "env.obs_size", default=41))
        from paint_rl.learn.models import keep_channels_last

        # loaded to be run only: its convolutions skip the per-call weight copy (same outputs)
        actor, critic = (None if m is None else keep_channels_last(m.to(device)) for m in (actor, critic))
        agent = cls(
            actor,
            critic,
            layout=layout,
            size=size,
            color=color,
            proposals=proposals,
            temperature=temperature,
            sampling=sampling,
            retries=retries,
            stop=stop,
            stop_ratio=stop_ratio,
            seed=seed,
            brush=str(OmegaConf.select(cfg, "env.brush", default="round")),
            alpha=float(OmegaConf.select(cfg, "env.alpha", default=1.0)),
            device=device,
        )
        agent.sample = sample
        agent.checkpoint = str(path)  # the file the weights came from (metrics.json records it)
        for key in ("width_range", "max_move", "alpha", "brush", "canvas_size"):
            value = OmegaConf.select(cfg, f"env.{key}", default=None)
            if value is not None:
                agent.options[key] = tuple(value) if key == "width_range" else value
        agent.check(device)
        log.info("loaded policy from %s (layout %s, options %s)", path, layout, agent.options)
        return agent


AGENTS = ("greedy", "policy", "random", "greedy-window")


def make_agent(
    name: str,
    *,
    checkpoint: str | Path | None = None,
    seed: int = 0,
    device: torch.device | str = "cpu",
    k: int | None = None,
    color_fraction: float = 0.5,
    brush: str | Brush = "round",
    alpha: float = 1.0,
    policy_color: str = "policy",
    proposals: int = 1,
    temperature: float = 1.0,
    sampling: str = DEFAULT_SAMPLING,
    retries: int = 0,
    stop: str = DEFAULT_STOP,
    stop_ratio: float | None = None,
):
    """An agent by name: ``"greedy"`` (the whole-image greedy search,
    :class:`~paint_rl.painter.stroke_search.StrokeSearch`), ``"policy"`` (``checkpoint``, default the
    bundled policy; ``proposals``: :class:`PolicyAgent`'s learned search), ``"random"``, or ``"greedy-window"`` (:class:`GreedyAgent`, the greedy search
    inside the policy's 41 x 41 windows). ``k``: candidates per stroke (``None``: the agent's
    default); ``color_fraction``: ``greedy-window`` only; ``stop``: :class:`PolicyAgent`'s rule for
    retiring a window; ``stop_ratio``: its gain rule's ratio, for ``policy`` and ``greedy-window``
    (``None``: the agent's default, :data:`DEFAULT_STOP_RATIO` and 0)."""
    if name == "greedy":
        from paint_rl.painter.stroke_search import SearchConfig, StrokeSearch

        config = SearchConfig() if k is None else SearchConfig(k=k)
        return StrokeSearch(config, alpha=alpha, seed=seed)
    if name == "greedy-window":
        return GreedyAgent(
            k=64 if k is None else k,
            color_fraction=color_fraction,
            brush=brush,
            alpha=alpha,
            stop_ratio=0.0 if stop_ratio is None else stop_ratio,
            seed=seed,
            device=device,
        )
    if name == "random":
        return RandomAgent(seed=seed, device=device)
    if name == "policy":  # checkpoint None: the bundled policy
        return PolicyAgent.from_checkpoint(
            checkpoint,
            device=device,
            color=policy_color,
            proposals=proposals,
            temperature=temperature,
            sampling=sampling,
            retries=retries,
            stop=stop,
            stop_ratio=DEFAULT_STOP_RATIO if stop_ratio is None else stop_ratio,
            seed=seed,
        )
    raise ValueError(f"unknown agent {name!r}; choose one of {AGENTS}")
