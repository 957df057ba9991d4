"""The runtime painter: paint an image of any size with an agent that works on 41 x 41 windows.

Algorithm (docs/design.md, section 6, ``docs/painting.md``):

1. Scales go coarse to fine: at scale ``s`` a window covers ``41 s`` pixels of the image and is
   seen by the agent resampled to 41 x 41 (area average), exactly like the env's canvas, through
   :func:`paint_rl.envs.observation.build_observation` (inside the agent). The stroke budget is split over the
   scales in proportion to ``s ** -scale_power`` (``1 / s^2`` by default).
2. Up to ``max_windows`` windows are painted as one batch. A window's *extended region* (the
   window plus the largest stroke radius, rounded up) never overlaps another active window's, so
   the strokes of one batch step touch disjoint pixels and commute: re-rendering the stroke list
   in order gives the same image.
3. Window positions are drawn with probability proportional to the squared error under the
   window, from a grid of per-cell error sums that is updated only where strokes landed (no
   per-stroke work over the whole canvas).
4. An agent paints a window until it says stop (the policy's stroke gains less than a tenth of the
   batch's mean gain, or its critic predicts a negative return; the greedy search finds no
   improving stroke) or ``window_steps`` strokes are painted; a new window takes its place. Painting stops when the loss is under ``loss_threshold`` or the
   budget is spent.
5. Actions are decoded in window pixels by the env's :class:`~paint_rl.envs.sim.ActionDecoder` and
   mapped to full resolution (positions through pixel centres, widths times ``s``); the medium
   draws them at full resolution.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from paint_rl.envs.data import MAX_PIXELS, ImageError, load_image, to_rgb8
from paint_rl.envs.sim import ActionDecoder
from paint_rl.painter.agents import Agent, GreedyAgent
from paint_rl.painter.interrupt import StopRequest
from paint_rl.painter.metrics import image_metrics
from paint_rl.painter.outputs import OutputConflict, json_safe, publish, snapshot
from paint_rl.painter.stroke_search import StrokeSearch
from paint_rl.render.geometry import stroke_box
from paint_rl.render.images import to_hwc8
from paint_rl.render.media import TensorMedium, crop_batch, read_windows
from paint_rl.render.strokes import StrokeList, write_svg, write_timelapse

log = logging.getLogger(__name__)

__all__ = ["START_CHOICES", "PaintResult", "Painter", "PainterConfig", "paint_image", "write_outputs"]


#: Where the brush starts in a new window (:attr:`PainterConfig.start`).
START_CHOICES = ("error", "uniform")


@dataclass
class PainterConfig:
    """Options of the runtime painter.

    Attributes:
        window: observation size (the policy's training canvas side).
        scales: window scales, coarse to fine (``None``: powers of two from the largest window
            whose side is at most half the image's short side, down to 1, and never fewer than
            two: below 4 windows a side, scale 2 still paints first; ``bench/small_images.py``;
            with ``coarse_floor``, coarser at budgets too low to visit that scale's tiles:
            :meth:`scales_for`, ``bench/coarse_top.py``).
        max_windows: windows painted per batch step.
        window_steps: strokes per window before it is retired at the latest (short stays let
            the error-driven placement move the work to where the error is).
        loss_threshold: stop once the L2 loss (on [0, 1]) is under this.
        max_move: brush move range in window pixels (``None``: ``window // 2``, the env default).
        width_range: stroke diameters in window pixels (the env's ``width_range``).
        alpha: stroke opacity.
        cell: side in pixels of the cells of the error grid (window positions snap to it).
        stall_steps: a scale ends after this many consecutive steps that painted nothing.
        plateau_strokes, plateau_tol: a scale ends when its loss has not fallen by a fraction
            ``plateau_tol`` over the last :meth:`plateau_window` strokes (a budget far beyond what
            the image needs stops instead of running on with a flat loss; 0: never).
        start: brush start position in a new window: ``"error"`` (default since 2026-12-18,
            session 16: drawn in proportion to the window's squared error) or ``"uniform"`` (as
            in the env). On centre crops of the training images the error-drawn start painted
            0.4 to 1.3 dB better with the policy and 0.8 to 1.4 dB with the greedy search in
            windows, at about the same time (``docs/painting.md``).
        scale_power: the stroke budget of scale ``s`` is proportional to ``s ** -scale_power``
            (2: the same number of strokes per window area at every scale; 1 gives the coarse
            scales more, about 1 to 2 points of cumulative reward better with the greedy agent
            at 1000 strokes on 400 x 400, but slower: coarse strokes cost more).
        coarse_floor: the coarsest scale gets at least the strokes to visit each of its window
            tiles once (``window_steps`` a tile, at most half the budget), the other scales
            sharing the rest by ``scale_power`` (:meth:`budgets`; binds at low budgets only,
            e.g. under about 1900 strokes on 400 x 400; ``bench/scale_power.py --floor``).
        polish: after painting, refine all strokes jointly for this many gradient steps
            (:func:`paint_rl.painter.polish.polish`; 0: not). Needs the default medium with the
            round brush and opaque strokes. ``None`` (default): up to :data:`DEFAULT_POLISH`
            steps, within :data:`POLISH_WORK`, for the greedy search's paintings of at most
            :data:`POLISH_STROKES` strokes on such a medium, else none.
    """

    window: int = 41
    scales: tuple[int, ...] | None = None
    max_windows: int = 256
    window_steps: int = 10
    loss_threshold: float = 1e-4
    max_move: float | None = None
    width_range: tuple[float, float] = (1.0, 12.0)
    alpha: float = 1.0
    cell: int = 8
    stall_steps: int = 4
    start: str = "error"
    scale_power: float = 2.0
    coarse_floor: bool = True
    plateau_strokes: int = 5000
    plateau_tol: float = 1e-3
    polish: int | None = None

    @classmethod
    def for_policy(cls, options: dict, **settings) -> PainterConfig:
        """A config with ``settings`` and the stroke options a policy was trained with
        (``PolicyAgent.options``: ``width_range``, ``max_move``, ``alpha``; windows seen at its
        ``canvas_size``); empty ``options`` leave the defaults."""
        config = cls(
            **settings, **{k: options[k] for k in ("width_range", "max_move", "alpha") if k in options}
        )
        if "canvas_size" in options:  # windows are seen at the policy's training canvas size
            config.window = int(options["canvas_size"])
        return config

    def plateau_window(self, height: int, width: int) -> int:
        """Strokes without a relative loss improvement of ``plateau_tol`` after which a scale ends
        (at least ``plateau_strokes``, more on large images; 0: never)."""
        return 0 if self.plateau_strokes <= 0 else max(self.plateau_strokes, height * width // 50)

    def decoder(self) -> ActionDecoder:
        move = self.window // 2 if self.max_move is None else self.max_move
        return ActionDecoder(self.window, move, self.width_range)

    def budgets(self, scales: tuple[int, ...], strokes: int, height: int, width: int) -> list[float]:
        """Strokes for each of ``scales``: shares in proportion to ``s ** -scale_power``; with
        ``coarse_floor``, the coarsest scale gets at least enough to visit every one of its window
        tiles once (``window_steps`` strokes each, at most half the budget) and the other scales
        share the rest in the same proportions."""
        weights = [float(s) ** -self.scale_power for s in scales]
        budgets = [strokes * wt / sum(weights) for wt in weights]
        if self.coarse_floor and len(scales) > 1:
            floor = min(self.window_steps * self.tiles(scales[0], height, width), strokes / 2)
            if budgets[0] < floor:
                rest = weights[1:]
                budgets = [floor] + [(strokes - floor) * wt / sum(rest) for wt in rest]
        return budgets

    def tiles(self, scale: int, height: int, width: int) -> int:
        """How many windows of scale ``scale`` tile a ``height`` x ``width`` image."""
        side = self.window * scale
        return math.ceil(height / side) * math.ceil(width / side)

    def scales_for(self, height: int, width: int, strokes: int | None = None) -> tuple[int, ...]:
        """The window scales, coarse to fine: ``scales`` if set, else powers of two from the
        largest window whose side is at most half the image's short side (never fewer than two).
        With ``coarse_floor`` and a budget of ``strokes``, coarser still while half the budget
        cannot visit every window tile of the coarsest scale once (:meth:`budgets`), as long as
        its window fits the short side (``bench/coarse_top.py``)."""
        if self.scales is not None:
            scales = tuple(int(s) for s in self.scales)
            if any(s < 1 for s in scales) or list(scales) != sorted(scales, reverse=True):
                raise ValueError(f"scales must be positive integers, coarse to fine, got {scales}")
            return scales
        short = min(height, width)
        top = 2  # even on small images a coarse pass first covers the canvas (bench/small_images.py)
        while self.window * top * 2 * 2 <= short:
            top *= 2
        if self.coarse_floor and strokes is not None:
            while (
                strokes / 2 < self.window_steps * self.tiles(top, height, width)
                and self.window * top * 2 <= short
            ):
                top *= 2
        return tuple(2**i for i in range(int(math.log2(top)), -1, -1))


@dataclass
class PaintResult:
    """What :meth:`Painter.paint` returns."""

    image: Tensor  # (3, H, W) on CPU
    target: Tensor  # (3, H, W) on CPU
    strokes: StrokeList
    initial_loss: float
    loss: float
    seconds: float
    history: list[dict] = field(default_factory=list)
    #: indices of the strokes that start each batch of strokes painted together (disjoint boxes)
    batches: list[int] = field(default_factory=list)
    #: the painting was stopped early by Ctrl-C (:mod:`paint_rl.painter.interrupt`): the strokes so far
    interrupted: bool = False

    def metrics(self) -> dict:
        out = image_metrics(self.image, self.target, initial_loss=self.initial_loss)
        out.update(
            strokes=len(self.strokes),
            seconds=self.seconds,
            initial_l2=self.initial_loss,
            interrupted=self.interrupted,
        )
        if not len(self.strokes):  # the start canvas itself: no reward (not a rounding difference)
            out["cumulative_reward"] = 0.0
        return out


class _Stopped(Exception):
    """Raised inside the polish's step callback once a stop was requested (Ctrl-C)."""


class _Plateau:
    """Tracks a scale's best loss; :meth:`reached` once it has not improved over ``window`` strokes."""

    def __init__(self, window: int, tol: float, count: int, loss: float):
        self.window, self.tol, self.best, self.best_at = window, tol, loss, count

    def reached(self, painter: Painter) -> bool:
        if self.window <= 0:
            return False
        loss = painter.loss()
        if loss < self.best * (1.0 - self.tol):
            self.best, self.best_at = loss, painter.count
            return False
        if painter.count - self.best_at < self.window:
            return False
        painter.plateaus = getattr(painter, "plateaus", 0) + 1
        log.info(
            "the loss (%.5f) has not improved by %.1g over the last %d strokes: ending this scale at %d strokes",
            loss,
            self.tol,
            self.window,
            painter.count,
        )
        return True


#: Windows an agent declines before painting anything weigh this much less when the next windows
#: are drawn at that scale; an agent may set its own (``decline_penalty``; 1: no penalty).
DECLINE_PENALTY = 0.05


class _Slots:
    """The active windows of one scale (all tensors indexed by slot)."""

    def __init__(self, n: int, window: int, size: int, device):
        self.active = torch.zeros(n, dtype=torch.bool, device=device)
        self.origin = torch.zeros((n, 2), dtype=torch.long, device=device)  # window top-left
        self.position = torch.zeros((n, 2), device=device)  # brush, window pixels
        self.steps = torch.zeros(n, dtype=torch.long, device=device)
        self.canvas = torch.zeros((n, 3, window, window), device=device)
        self.target = torch.zeros((n, 3, window, window), device=device)
        self.size = size


#: ``PainterConfig(polish=None)``: the greedy search's paintings of at most ``POLISH_STROKES``
#: strokes are polished for up to ``DEFAULT_POLISH`` steps, fewer where the strokes' regions are
#: large (at most ``POLISH_WORK`` region pixels times steps: 60 steps of a 1000-stroke painting
#: of 400 x 400; none when fewer than 10 steps fit; docs/painting.md, "Polish")
DEFAULT_POLISH, POLISH_STROKES, POLISH_WORK = 60, 2000, 70e6

#: the whole-image search paints in strips (``workers > 1``) from this many strokes on: below,
#: the run is short anyway and one process keeps every stroke free to cross the whole image
STRIP_STROKES = 5000


def _can_fork() -> bool:
    """Whether strips can be painted in forked processes (not on Windows)."""
    import multiprocessing

    return "fork" in multiprocessing.get_all_start_methods()


class Painter:
    """Paints a target image with an :class:`~paint_rl.painter.agents.Agent` on a medium.

    Args:
        agent: chooses the strokes: an :class:`~paint_rl.painter.agents.Agent` painting 41 x 41 windows,
            or a :class:`~paint_rl.painter.stroke_search.StrokeSearch`, which paints the whole image
            itself (the default).
        config: a :class:`PainterConfig`.
        device: torch device of the target and the default medium.
        seed: seed of the window sampler.
        progress: show a tqdm progress bar (strokes, loss, elapsed time).
        workers: processes the whole-image search paints with, one strip of the image each
            (:mod:`paint_rl.painter.strips`; on the CPU, the default medium, budgets of at least
            :data:`STRIP_STROKES` strokes and strips of at least
            :data:`~paint_rl.painter.strips.MIN_STRIP` pixels; otherwise one).
        keep_on_interrupt: Ctrl-C while painting (main thread) ends the painting after the step
            in progress and :meth:`paint` returns the strokes so far (``PaintResult.interrupted``);
            a second Ctrl-C interrupts at once. Off by default (Ctrl-C raises
            ``KeyboardInterrupt``, so a loop over paintings stops); ``paint-rl paint`` turns it on.
            :meth:`stop` works either way.
    """

    def __init__(
        self,
        agent: Agent | None = None,
        config: PainterConfig | None = None,
        *,
        device: torch.device | str = "cpu",
        seed: int = 0,
        progress: bool = False,
        workers: int = 1,
        keep_on_interrupt: bool = False,
    ):
        if int(workers) < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = int(workers)
        self.device = torch.device(device)
        self.agent = agent if agent is not None else StrokeSearch(seed=seed)
        self.config = config or PainterConfig()
        if self.config.start not in START_CHOICES:
            raise ValueError(f"start must be one of {START_CHOICES}, got {self.config.start!r}")
        self.decoder = self.config.decoder()
        self.scales: tuple[int, ...] = ()  # the window scales of the last paint (scales_for)
        self._stop = StopRequest()  # a new one for each paint
        self.keep_on_interrupt = bool(keep_on_interrupt)
        self.seed = seed
        self.progress = progress

    # ------------------------------------------------------------------ public
    @torch.no_grad()
    def paint(self, target: Tensor, strokes: int, *, medium=None) -> PaintResult:
        """Paint ``target`` (``(3, H, W)`` in [0, 1]) with at most ``strokes`` strokes."""
        cfg = self.config
        if target.ndim != 3 or target.shape[0] != 3:
            raise ValueError(f"target must be (3, H, W), got {tuple(target.shape)}")
        _, h, w = target.shape
        if h < cfg.window or w < cfg.window:
            raise ImageError(f"the image ({w} x {h}) is smaller than the {cfg.window} x {cfg.window} window")
        if strokes < 0:
            raise ValueError(f"strokes must be >= 0, got {strokes}")
        self.target = target.to(self.device, torch.float32)
        self.medium = medium if medium is not None else TensorMedium(h, w, device=self.device)
        if tuple(self.medium.shape) != (3, h, w):
            raise ValueError(f"the medium is {tuple(self.medium.shape)}, the image (3, {h}, {w})")
        self.polished, self._polish_work = self._polish_plan(strokes)
        self.generator = torch.Generator(device=self.device).manual_seed(self.seed)
        self.h, self.w = h, w
        self._start = self.medium.image().cpu() if self.polished else None
        self._init_error()
        initial = self.loss()
        scales = self.scales = cfg.scales_for(h, w, strokes)
        budgets = cfg.budgets(scales, strokes, h, w)
        self._parts: list[StrokeList] = []
        self.count = 0
        self.strips = 1  # processes the search painted with (paint_rl.painter.strips)
        self.history = [{"strokes": 0, "loss": initial, "seconds": 0.0, "scale": scales[0]}]
        start = time.perf_counter()
        bar = None
        if self.progress:
            from paint_rl.render.progress import progress_bar

            bar = progress_bar(strokes, "stroke", "painting")
        self._bar = bar
        self._stop = StopRequest()
        # until the polish is done: Ctrl-C keeps what is painted (with keep_on_interrupt)
        with self._stop.on_sigint() if self.keep_on_interrupt else contextlib.nullcontext():
            self._paint_all(strokes, scales, budgets, start)
            return self._finish(strokes, h, w, initial, start)

    def stop(self) -> None:
        """While :meth:`paint` runs (from another thread or a callback): end the painting after
        the current step and return the strokes so far, unpolished (``PaintResult.interrupted``).
        With ``keep_on_interrupt``, Ctrl-C in the main thread does the same."""
        self._stop.request()

    def _paint_all(self, strokes: int, scales: tuple[int, ...], budgets: list[float], start: float) -> None:
        cfg, bar = self.config, self._bar
        try:
            if isinstance(self.agent, StrokeSearch):
                self._search(strokes, start)
            else:
                end = 0.0
                for i, s in enumerate(scales):
                    end += budgets[i]
                    goal = strokes if i == len(scales) - 1 else round(end)
                    self._paint_scale(s, goal, start)
                    if self.loss() < cfg.loss_threshold or self._stop():
                        break
        finally:
            if bar is not None:
                bar.close()

    def _finish(self, strokes: int, h: int, w: int, initial: float, start: float) -> PaintResult:
        """The painting's result, polished first if planned (and not stopped)."""
        if self._stop():
            log.warning("stopped after %d of %d strokes; the painting so far is kept", self.count, strokes)
            self.polished = 0
        seconds = time.perf_counter() - start
        self.history.append({"strokes": self.count, "loss": self.loss(), "seconds": seconds, "scale": 1})
        spec = getattr(self.medium, "spec", None) or getattr(
            getattr(self.medium, "brush", None), "name", "round"
        )
        stroke_list = StrokeList.concat(self._parts, h, w, spec)
        if self.polished:
            from paint_rl.painter.polish import polish

            bar = None
            if self.progress:
                from paint_rl.render.progress import progress_bar

                bar = progress_bar(self.polished, "step", "polish")

            def on_polish(step: int, loss: float, steps: int) -> None:
                if self._stop():
                    raise _Stopped
                if bar is not None:
                    if bar.total != steps:  # fewer steps fit the work budget
                        bar.total = steps
                    bar.set_postfix(loss=f"{loss:.5f}", refresh=False)
                    bar.update(1)

            try:
                refined = polish(
                    stroke_list,
                    self.target.cpu(),
                    steps=self.polished,
                    background=self._start,
                    work=self._polish_work,
                    on_step=on_polish,
                )
            except _Stopped:  # the painting stays as it was before the polish
                log.warning("polish stopped; the painting is kept unpolished")
                self.polished = 0
            else:
                if refined.used:  # else the painting stays as it was
                    stroke_list = refined.strokes
                    self.medium.canvas.copy_(refined.image.to(self.medium.canvas.device))
                    self._init_error()
                seconds = time.perf_counter() - start
                self.polished = refined.steps
                self.history.append(
                    {"strokes": self.count, "loss": self.loss(), "seconds": seconds, "scale": 0}
                )
            finally:
                if bar is not None:
                    bar.close()
        batches = np.cumsum([0] + [len(p) for p in self._parts[:-1]]).tolist() if self._parts else []
        return PaintResult(
            image=self.medium.image().cpu(),
            target=self.target.cpu(),
            strokes=stroke_list,
            initial_loss=initial,
            loss=self.loss(),
            seconds=seconds,
            history=self.history,
            batches=batches,
            interrupted=self._stop(),
        )

    def _polish_plan(self, strokes: int) -> tuple[int, float | None]:
        """Steps and work budget of the polish after painting ``strokes`` (``PainterConfig.polish``)."""
        cfg = self.config
        polishable = _polishable(self.medium, self.agent, cfg)
        if cfg.polish is None:  # by default: small budgets of the greedy search, within the work cap
            default = polishable and isinstance(self.agent, StrokeSearch) and strokes <= POLISH_STROKES
            return (DEFAULT_POLISH if default else 0), POLISH_WORK
        if cfg.polish < 0:
            raise ValueError(f"polish must be >= 0, got {cfg.polish}")
        if cfg.polish and not polishable:
            raise ValueError(
                "polish needs the default medium with the round brush and opaque strokes "
                f"(got {type(self.medium).__name__}, alpha {cfg.alpha})"
            )
        return int(cfg.polish), None  # the steps asked for, whatever they cost

    def loss(self) -> float:
        """The current L2 loss on [0, 1], from the error grid."""
        return float(self.err.sum()) / (3 * self.h * self.w)

    def _search(self, strokes: int, start: float) -> None:
        """Paint with the whole-image greedy search (:class:`~paint_rl.painter.stroke_search.StrokeSearch`)."""
        search: StrokeSearch = self.agent  # type: ignore[assignment]
        if self.workers > 1 and strokes >= STRIP_STROKES and self.device.type == "cpu" and _can_fork():
            from paint_rl.painter.strips import strips_for

            strips = strips_for(self.h, self.w, self.workers)
            if len(strips) > 1 and type(self.medium) is TensorMedium:
                self._search_strips(strokes, strips, start)
                return

        def on_step(p0, p1, width, color, size):
            q = search.q
            self._add_part(p0, p1, width, color, q, search.alpha)
            last = self.history[-1]
            if self.count - last["strokes"] >= 500 or last["scale"] != q:
                loss = search.loss()
                self.history.append(
                    {"strokes": self.count, "loss": loss, "seconds": time.perf_counter() - start, "scale": q}
                )
            if self._bar is not None:
                self._bar.set_postfix(size=f"{size:.1f}", refresh=False)
                self._bar.update(self.count - self._bar.n)

        search.paint(
            self.target,
            self.medium,
            strokes,
            on_step=on_step,
            stop_loss=self.config.loss_threshold,
            should_stop=self._stop,
        )
        self._init_error()  # the error grid of the painted canvas (loss, metrics)

    def _search_strips(self, strokes: int, strips: list, start: float) -> None:
        """The whole-image search in one process per strip (:func:`~paint_rl.painter.strips.paint_strips`)."""
        from paint_rl.painter.strips import paint_strips

        search: StrokeSearch = self.agent  # type: ignore[assignment]
        bar = self._bar

        def on_progress(count: int) -> None:
            if bar is not None:
                bar.update(count - bar.n)

        parts, history, info = paint_strips(
            search,
            self.target,
            self.medium,
            strokes,
            strips,
            stop_loss=self.config.loss_threshold,
            on_progress=on_progress,
            start=start,
            should_stop=self._stop,
        )
        search.cfg = search.config.resolved(strokes)  # the effort every strip used (metrics.json)
        for _, p0, p1, width, color, q in parts:
            self._add_part(*(torch.from_numpy(v) for v in (p0, p1, width, color)), q, search.alpha)
        self.history += [{"strokes": c, "loss": loss, "seconds": sec, "scale": 0} for sec, c, loss in history]
        self.strips = len(strips)
        log.debug("strips: %s, %d steps at most", strips, info["steps"])
        self._init_error()

    def _add_part(self, p0: Tensor, p1: Tensor, width: Tensor, color: Tensor, q: int, alpha: float) -> None:
        """Keep a batch of the search's strokes (drawn at pool factor ``q``) in the stroke list."""
        n = p0.shape[0]
        self._parts.append(
            StrokeList(
                p0.cpu(),
                p1.cpu(),
                width.cpu(),
                color.cpu(),
                torch.full((n,), alpha),
                torch.full((n,), q, dtype=torch.int32),
                self.h,
                self.w,
            )
        )
        self.count += n

    # ------------------------------------------------------------------ error grid
    def _init_error(self) -> None:
        g = self.config.cell
        hc, wc = -(-self.h // g), -(-self.w // g)
        self.err = torch.zeros((hc, wc), dtype=torch.float64, device=self.device)
        rows = max(g, (4_000_000 // (3 * self.w)) // g * g)  # a few MB at a time
        for r0 in range(0, self.h, rows):
            r1 = min(self.h, r0 + rows)
            canvas = self.medium.read(r0, 0, r1, self.w)
            sq = (canvas.to(self.device) - self.target[:, r0:r1]).square_().sum(0)
            pad = (0, wc * g - self.w, 0, (-(-(r1 - r0) // g)) * g - (r1 - r0))
            cells = F.avg_pool2d(F.pad(sq, pad)[None, None].double(), g, divisor_override=1)[0, 0]
            self.err[r0 // g : r0 // g + cells.shape[0]] = cells

    def _after_draw(self, slots: _Slots, idx: Tensor, boxes: Tensor, s: int) -> None:
        """Bring the error grid and the windows' 41 x 41 canvas views up to date where strokes
        landed (``boxes``, ``(n, 4)`` pixel boxes ``r0, c0, r1, c1`` of the strokes of ``idx``).

        For the error grid only cell-aligned regions around each stroke are read, padded to the
        largest of the batch, so that cost follows the strokes' size, not the canvas's.
        """
        g = self.config.cell
        # error cells covering each box
        lo = torch.div(boxes[:, :2], g, rounding_mode="floor")
        hi = torch.div(boxes[:, 2:] + g - 1, g, rounding_mode="floor")
        nh, nw = (int(v) for v in (hi - lo).amax(0).clamp_min(1))
        origin = lo * g
        canvas = read_windows(self.medium, origin, nh * g, nw * g).to(self.device)
        target = crop_batch(self.target, origin, nh * g, nw * g)
        # outside the image both crops read 0, so those pixels add no error
        sq = (canvas - target).square_().sum(1, keepdim=True)
        cells = F.avg_pool2d(sq, g, divisor_override=1)[:, 0].double()  # (n, nh, nw)
        rc = lo[:, 0, None] + torch.arange(nh, device=self.device)
        cc = lo[:, 1, None] + torch.arange(nw, device=self.device)
        ok = ((rc < self.err.shape[0])[:, :, None]) & ((cc < self.err.shape[1])[:, None, :])
        k, i, j = ok.nonzero(as_tuple=True)
        self.err[rc[k, i], cc[k, j]] = cells[k, i, j]
        # the windows' views, whole: no other window's stroke reaches into them (disjoint extended
        # regions), so this equals refreshing only the view pixels under the boxes, in one read
        slots.canvas[idx] = self._window_view(slots.origin[idx], s, target=False)

    def _reach(self, width: Tensor) -> Tensor:
        """How far strokes of diameter ``width`` may paint past their segment in this medium."""
        brush = getattr(self.medium, "brush", None)
        reach = brush.margin(width) if hasattr(brush, "margin") else width / 2 + 0.5
        return reach + float(getattr(self.medium, "margin", 0))

    # ------------------------------------------------------------------ one scale
    def _geometry(self, s: int) -> tuple[int, int]:
        """Window side and stroke margin (how far a stroke's box can reach past the window) at
        scale ``s``, in pixels."""
        cfg = self.config
        size = cfg.window * s
        # stroke_box reaches the brush's margin + 1 px past an endpoint, rounded outwards
        reach = float(self._reach(torch.tensor([cfg.width_range[1] * s]))[0])
        margin = math.ceil(reach + 2.0)
        return size, margin

    def _paint_scale(self, s: int, goal: int, start: float) -> None:
        from tensordict import TensorDict  # only the window agents need it (a slow import)

        cfg = self.config
        size, margin = self._geometry(s)
        # at most this many extended regions fit side by side (each holds its window, in the image)
        span = size + 2 * margin
        fit = ((self.h + 2 * margin) // span) * ((self.w + 2 * margin) // span)
        slots = _Slots(max(1, min(cfg.max_windows, fit)), cfg.window, size, self.device)
        penalty = torch.ones_like(self.err)
        decline = getattr(self.agent, "decline_penalty", None)
        decline = DECLINE_PENALTY if decline is None else float(decline)
        stalled = 0
        plateau = _Plateau(cfg.plateau_window(self.h, self.w), cfg.plateau_tol, self.count, self.loss())
        while (
            self.count < goal
            and self.loss() >= cfg.loss_threshold
            and not plateau.reached(self)
            and not self._stop()
        ):
            self._refill(slots, s, margin, penalty)
            idx = slots.active.nonzero()[:, 0]
            if idx.numel() == 0:
                break
            windows = TensorDict(
                {
                    "canvas": slots.canvas[idx],
                    "target": slots.target[idx],
                    "position": slots.position[idx],
                    "step_count": slots.steps[idx, None],
                },
                batch_size=[idx.numel()],
                device=self.device,
            )
            action, keep = self.agent.act(windows, self.decoder)
            keep = keep.to(self.device).reshape(-1).bool()
            room = goal - self.count
            if int(keep.sum()) > room:  # the budget ends inside this step
                keep &= torch.cumsum(keep.long(), 0) <= room
            drawn = int(keep.sum())
            if drawn:
                self._draw(slots, idx[keep], action[keep], s)
            stalled = stalled + 1 if drawn == 0 else 0
            # retire windows the agent stopped or that used up their steps
            retire = idx[~keep]
            fruitless = retire[slots.steps[retire] == 0]
            if fruitless.numel() and decline < 1:
                self._penalise(penalty, slots, fruitless, decline)
            slots.active[retire] = False
            slots.active[slots.steps >= cfg.window_steps] = False
            self._report(s, start)
            if stalled >= cfg.stall_steps:
                log.debug("scale %d: nothing painted in %d steps; next scale", s, stalled)
                break

    def _draw(self, slots: _Slots, idx: Tensor, action: Tensor, s: int) -> None:
        cfg = self.config
        p0, p1, width, color = self.decoder(slots.position[idx], action)
        origin = slots.origin[idx].to(p0.dtype)
        # window pixel i covers full-resolution pixels [i s, (i + 1) s): its centre is (i + 0.5) s - 0.5
        f0 = origin + (p0 + 0.5) * s - 0.5
        f1 = origin + (p1 + 0.5) * s - 0.5
        fw = width * s
        n = idx.numel()
        alpha = torch.full((n,), cfg.alpha, device=self.device)
        self.medium.draw(f0, f1, fw, color, cfg.alpha)
        self._parts.append(
            StrokeList(
                f0.cpu(),
                f1.cpu(),
                fw.cpu(),
                color.cpu(),
                alpha.cpu(),
                torch.full((n,), s, dtype=torch.int32),
                self.h,
                self.w,
            )
        )
        self.count += n
        slots.position[idx] = p1
        slots.steps[idx] += 1
        self._after_draw(slots, idx, stroke_box(f0, f1, fw, self.h, self.w, self._reach(fw)), s)

    def _window_view(self, origin: Tensor, s: int, *, target: bool) -> Tensor:
        size = self.config.window * s
        if target:
            crops = crop_batch(self.target, origin, size, size)
        else:
            crops = read_windows(self.medium, origin, size, size).to(self.device)
        return crops if s == 1 else F.avg_pool2d(crops, s)

    # ------------------------------------------------------------------ window placement
    def _refill(self, slots: _Slots, s: int, margin: int, penalty: Tensor) -> None:
        free = (~slots.active).nonzero()[:, 0]
        if free.numel() == 0:
            return
        cand = self._sample_origins(s, penalty, min(4 * free.numel() + 16, 2048))
        if cand is None:
            return
        size = slots.size
        # pixel extents of extended regions: [origin - margin, origin + size + margin)
        lo_c = cand - margin
        hi_c = cand + size + margin
        act = slots.active.nonzero()[:, 0]
        if act.numel():
            lo_a = slots.origin[act] - margin
            hi_a = slots.origin[act] + size + margin
            clash = ((lo_c[:, None] < hi_a[None]) & (lo_a[None] < hi_c[:, None])).all(-1).any(1)
            lo_c, hi_c, cand = lo_c[~clash], hi_c[~clash], cand[~clash]
        if cand.shape[0] == 0:
            return
        lo, hi = lo_c.cpu().numpy(), hi_c.cpu().numpy()
        conflict = ((lo[:, None] < hi[None]) & (lo[None] < hi[:, None])).all(-1)
        chosen: list[int] = []
        blocked = np.zeros(len(lo), dtype=bool)
        for i in range(len(lo)):
            if blocked[i]:
                continue
            chosen.append(i)
            if len(chosen) == free.numel():
                break
            blocked |= conflict[i]
        new = cand[torch.as_tensor(chosen, device=self.device)]
        slot = free[: len(chosen)]
        slots.active[slot] = True
        slots.origin[slot] = new
        slots.steps[slot] = 0
        target = self._window_view(new, s, target=True)
        canvas = self._window_view(new, s, target=False)
        slots.target[slot], slots.canvas[slot] = target, canvas
        slots.position[slot] = self._start_positions(canvas, target)

    def _start_positions(self, canvas: Tensor, target: Tensor) -> Tensor:
        """Brush start positions in new windows (window pixels): uniform like the env's, or with
        ``start="error"`` drawn in proportion to the squared error of the window's pixels."""
        n, window = canvas.shape[0], self.config.window
        if self.config.start == "uniform":
            return torch.rand((n, 2), generator=self.generator, device=self.device) * (window - 1)
        weight = (canvas - target).square().sum(1).flatten(1) + 1e-12
        pick = torch.multinomial(weight, 1, generator=self.generator)[:, 0]
        return torch.stack([pick // window, pick % window], 1).to(canvas.dtype)

    def _sample_origins(self, s: int, penalty: Tensor, n: int) -> Tensor | None:
        """``n`` window origins (full-res pixels) drawn in proportion to the error under them."""
        g, size = self.config.cell, self.config.window * s
        nw = -(-size // g)  # window side in cells
        weight = (self.err * penalty).clamp_min(0)
        integral = F.pad(weight.cumsum(0).cumsum(1), (1, 0, 1, 0))
        hc, wc = weight.shape
        rr = torch.arange(0, max(1, -(-(self.h - size) // g) + 1), device=self.device)
        cc = torch.arange(0, max(1, -(-(self.w - size) // g) + 1), device=self.device)
        r1 = (rr + nw).clamp(max=hc)
        c1 = (cc + nw).clamp(max=wc)
        score = (
            integral[r1[:, None], c1[None]]
            - integral[rr[:, None], c1[None]]
            - integral[r1[:, None], cc[None]]
            + integral[rr[:, None], cc[None]]
        )
        # over cells of no error the sums of the integral image can round to a hair below 0
        flat = score.flatten().float().clamp_min(0)
        if not bool((flat > 0).any()):
            return None
        pick = torch.multinomial(flat, n, replacement=True, generator=self.generator)
        pick = torch.unique(pick)
        pick = pick[torch.randperm(pick.numel(), generator=self.generator, device=self.device)]
        rows = (rr[pick // cc.numel()] * g).clamp(max=self.h - size)
        cols = (cc[pick % cc.numel()] * g).clamp(max=self.w - size)
        return torch.stack([rows, cols], 1)

    def _penalise(self, penalty: Tensor, slots: _Slots, idx: Tensor, factor: float) -> None:
        """Make windows the agent declined unlikely to be drawn again at this scale (their cells'
        weight times ``factor``)."""
        g = self.config.cell
        nw = -(-slots.size // g)
        for r, c in (slots.origin[idx] // g).tolist():
            penalty[r : r + nw, c : c + nw] *= factor

    def _report(self, s: int, start: float) -> None:
        elapsed = time.perf_counter() - start
        loss = self.loss()
        last = self.history[-1]
        if self.count - last["strokes"] >= 500 or last["scale"] != s:
            self.history.append({"strokes": self.count, "loss": loss, "seconds": elapsed, "scale": s})
        if self._bar is not None:
            self._bar.set_postfix(loss=f"{loss:.5f}", scale=s, refresh=False)
            self._bar.update(self.count - self._bar.n)  # tqdm throttles the redraws itself


# ---------------------------------------------------------------------- images and outputs
def _polishable(medium, agent, cfg: PainterConfig) -> bool:
    """Whether :func:`paint_rl.painter.polish.polish` can refine what ``agent`` paints on ``medium``."""
    brush = getattr(medium, "brush", None)
    alpha = getattr(agent, "alpha", cfg.alpha)
    return type(medium) is TensorMedium and getattr(brush, "name", None) == "round" and float(alpha) == 1.0


def _load_target(source, max_pixels: int) -> tuple[Tensor, str]:
    if isinstance(source, (str, os.PathLike)):
        array = load_image(source, max_pixels=max_pixels)
        name = str(source)
    else:
        array = source.numpy() if isinstance(source, Tensor) else np.asarray(source)
        if array.ndim == 3 and array.shape[0] in (1, 3, 4) and array.shape[-1] not in (1, 2, 3, 4):
            array = np.moveaxis(array, 0, -1)
        if array.ndim >= 2 and array.shape[0] * array.shape[1] > max_pixels:
            raise ImageError(f"array image: {array.shape[1]} x {array.shape[0]} exceeds {max_pixels} pixels")
        array = to_rgb8(array, "array image")
        name = "array"
    return torch.from_numpy(array).permute(2, 0, 1).float().div_(255.0), name


_NOW = object()  # write_outputs: take the snapshot of out_dir when called


def _to_png(image: Tensor, path: Path) -> None:
    from PIL import Image

    array = to_hwc8(image)
    # zlib level 1: about 10 % larger than the default level 6, several times faster to write
    Image.fromarray(array, "RGB").save(path, format="PNG", compress_level=1)


def write_outputs(
    result: PaintResult, out_dir: str | Path, *, metrics: dict, gif: bool | str = True, expected=_NOW
) -> Path:
    """Write ``painting.png``, ``strokes.npz``, ``painting.svg``, the time-lapse and
    ``metrics.json`` atomically: into a temporary folder next to ``out_dir``, renamed at the end.
    An existing ``out_dir`` is replaced only once the new one is complete; on error nothing is left.

    ``gif``: ``True`` or ``"gif"``: ``timelapse.gif``; ``"mp4"``: ``timelapse.mp4`` (needs PyAV);
    ``False``, ``None`` or ``"none"``: no time-lapse.

    ``expected``: what ``out_dir`` was when painting began (:func:`paint_rl.painter.outputs.snapshot`;
    default: what it is now). If it changed meanwhile, it is left untouched, the painting is kept
    beside it and :class:`~paint_rl.painter.outputs.OutputConflict` is raised. A write error is an
    ``OSError`` naming ``out_dir``.
    """
    video = _timelapse_kind(gif)
    out_dir = Path(out_dir)
    if expected is _NOW:
        expected = snapshot(out_dir)
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    except OSError as exc:
        raise OSError(f"{out_dir}: cannot write the outputs ({exc.strerror or exc})") from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes a private folder; give it the usual mode
        with ThreadPoolExecutor(max_workers=1) as pool:
            # the time-lapse (the slowest output; torch and the encoders release the GIL) beside
            # the others
            video_done = (
                pool.submit(write_timelapse, result.strokes, tmp / f"timelapse.{video}", runs=result.batches)
                if video
                else None
            )
            _to_png(result.image, tmp / "painting.png")
            result.strokes.save(tmp / "strokes.npz")
            write_svg(result.strokes, tmp / "painting.svg")
            if video_done is not None:
                video_done.result()  # its error, if any, is raised here
        (tmp / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2, allow_nan=False) + "\n")
        publish(tmp, out_dir, expected)
    except OutputConflict:
        raise
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OSError(f"{out_dir}: writing the outputs failed ({exc.strerror or exc})") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _timelapse_kind(gif) -> str | None:
    if gif is True or gif == "gif":
        return "gif"
    if gif in (False, None, "none"):
        return None
    if gif == "mp4":
        return "mp4"
    raise ValueError(f"time-lapse: expected gif, mp4 or none, got {gif!r}")


def paint_image(
    source,
    *,
    agent: Agent | None = None,
    strokes: int = 20_000,
    out_dir: str | Path | None = None,
    seed: int = 0,
    config: PainterConfig | None = None,
    device: torch.device | str = "cpu",
    max_pixels: int = MAX_PIXELS,
    medium=None,
    progress: bool = False,
    gif: bool | str = True,
    workers: int = 1,
    keep_on_interrupt: bool = False,
) -> dict:
    """Paint an image file or array and return its metrics (and write the outputs to ``out_dir``).

    Args:
        source: an image path, or an array/tensor (gray, RGB or RGBA; uint8, uint16 or float).
            Gray images are replicated to RGB, alpha is composited over white, 16-bit and float
            images are rescaled (:func:`paint_rl.envs.data.to_rgb8`).
        agent: the stroke chooser (default: the whole-image greedy search,
            :class:`~paint_rl.painter.stroke_search.StrokeSearch`).
        strokes: stroke budget.
        out_dir: output folder (see :func:`write_outputs`); nothing is written when ``None``.
        seed: seed of the window sampler (agents carry their own seeds).
        config: :class:`PainterConfig`.
        max_pixels: images with more pixels are refused (a decompression-bomb guard).
        medium: canvas backend (default: a white :class:`~paint_rl.render.media.TensorMedium`),
            or a function ``medium(height, width)`` that makes one for the image once it is read.
        gif: the time-lapse: ``True``/``"gif"``, ``"mp4"`` (needs PyAV) or ``False``/``"none"``.
        workers: processes of the whole-image search (:class:`Painter`).
        keep_on_interrupt: Ctrl-C ends the painting after its step, and the painting so far is
            written and returned (``metrics["interrupted"]``; :class:`Painter`).

    Returns:
        ``metrics``: ``l2``, ``l2_255``, ``psnr``, ``ssim``, ``cumulative_reward``, ``strokes``,
        ``seconds`` (painting time) and the run's settings.

    Raises:
        paint_rl.envs.data.ImageError: missing, unreadable, corrupt, too large or too small images.
    """
    target, name = _load_target(source, max_pixels)
    expected = None if out_dir is None else snapshot(out_dir)  # replaced at the end only if unchanged
    painter = Painter(
        agent,
        config,
        device=device,
        seed=seed,
        progress=progress,
        workers=workers,
        keep_on_interrupt=keep_on_interrupt,
    )
    window = painter.config.window
    if min(target.shape[1:]) < window:
        raise ImageError(
            f"{name}: the image ({target.shape[2]} x {target.shape[1]}) is smaller than the "
            f"{window} x {window} window"
        )
    if callable(medium) and not hasattr(medium, "draw"):  # made for the image's size
        medium = medium(int(target.shape[1]), int(target.shape[2]))
    result = painter.paint(target, strokes, medium=medium)
    metrics = result.metrics()
    metrics.update(
        image=name,
        height=int(target.shape[1]),
        width=int(target.shape[2]),
        agent=painter.agent.name,
        budget=strokes,
        seed=seed,
        device=str(painter.device),
        threads=torch.get_num_threads(),
        workers=painter.strips,  # processes the search painted with (strips)
        polish=painter.polished,  # joint refinement steps after painting (0: none)
        config={k: v for k, v in asdict(painter.config).items()},
        scales=list(painter.scales),
        plateau=getattr(painter, "plateaus", 0) > 0,  # a scale ended on a flat loss (PainterConfig)
    )
    if isinstance(painter.agent, StrokeSearch):  # it paints the whole image, not windows
        used = getattr(painter.agent, "cfg", painter.agent.config)  # the effort resolved for this budget
        metrics["search"] = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(used).items()}
        metrics["scales"] = sorted({int(v) for v in result.strokes.scale.tolist()}, reverse=True)
    if isinstance(painter.agent, GreedyAgent):
        metrics["stop_ratio"] = painter.agent.stop_ratio  # its gain rule (0: any gain)
    if hasattr(painter.agent, "proposals"):  # the policy's learned search
        agent = painter.agent
        metrics["learned_search"] = {
            "proposals": agent.proposals,
            "temperature": agent.temperature,
            "sampling": agent.sampling,
            "retries": agent.retries,
            "color": agent.color,
            "stop": agent.stop,
            "stop_ratio": agent.stop_ratio,
        }
        metrics["checkpoint"] = getattr(agent, "checkpoint", None)  # the policy's file
    if out_dir is not None:
        write_outputs(result, out_dir, metrics=metrics, gif=gif, expected=expected)
    log.info(
        "painted %s: %d strokes in %.2f s, L2 %.5f (%.1f on 0-255), PSNR %.2f dB, cumulative reward %.2f%%",
        name,
        metrics["strokes"],
        metrics["seconds"],
        metrics["l2"],
        metrics["l2_255"],
        metrics["psnr"],
        metrics["cumulative_reward"],
    )
    return metrics
