"""``paint-rl paint INPUT --strokes N --out DIR``: paint an image file with an agent.

Several inputs (``paint-rl paint a.jpg b.png --out DIR``, or a folder of images) are painted one
after the other into ``DIR/<name>`` each; one that cannot be painted is reported and skipped (exit
status 2 at the end).

Writes ``painting.png``, ``strokes.npz``, ``painting.svg``, ``timelapse.gif`` and ``metrics.json``
into ``DIR`` atomically (see :func:`paint_rl.painter.painter.write_outputs`). Exit status 0 on success and 2
on bad input (a missing, unreadable, corrupt, too large or too small image, a bad checkpoint, an
existing non-empty ``DIR`` without ``--overwrite``, a ``DIR`` that holds the input or the current
folder, or one the painter did not make without ``--force``, a ``DIR`` that another program made
while painting: the painting is then kept beside it); nothing is left in ``DIR`` on failure.
The bad inputs and what each gets are listed in docs/painting.md.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

import torch

from paint_rl.cli import load
from paint_rl.cli.options import add_learned_search, add_polish, add_start
from paint_rl.envs.data import MAX_PIXELS, image_files
from paint_rl.painter.agents import AGENTS, COLOR_MODES, DEFAULT_SAMPLING, DEFAULT_STOP, make_agent
from paint_rl.painter.outputs import check_out_dir
from paint_rl.painter.painter import PainterConfig, paint_image
from paint_rl.render.media import make_medium

#: The image painted when no input is given (see paint_rl/assets/README.md).
SAMPLE_IMAGE = Path(__file__).resolve().parents[1] / "assets" / "sample.jpg"

log = logging.getLogger(__name__)


def parse_scales(text: str) -> tuple[int, ...]:
    """``--scales 8,4,2,1`` as a tuple of ints (an argparse type)."""
    try:
        return tuple(int(s) for s in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--scales takes comma-separated integers, got {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "input",
        nargs="*",
        default=[str(SAMPLE_IMAGE)],
        help="image files to paint (PNG, JPEG, ...; default: the bundled sample, Chelsea the cat), "
        "or folders of them; with several, --out is the folder that gets one output folder per "
        "image, named after it",
    )
    parser.add_argument("--strokes", type=int, default=20_000, help="stroke budget (default 20000)")
    parser.add_argument(
        "--out",
        default=None,
        help="output folder (default outputs/paint/<input name>); with several inputs, the folder "
        "of their output folders, <out>/<input name> (default outputs/paint)",
    )
    parser.add_argument(
        "--agent",
        choices=AGENTS,
        default=None,
        help="who paints: greedy (the default: the whole-image greedy search), policy (a trained "
        "policy, the default when --checkpoint is given; without --checkpoint the bundled one, "
        "paint_rl/assets/policy.pt), random, greedy-window (the greedy search inside the policy's "
        "41 x 41 windows)",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="policy checkpoint for --agent policy (default: the bundled policy), or a shipped "
        "policy's name: bundled, deterministic (the best at --proposals 1)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the window sampler and the agent")
    parser.add_argument(
        "--policy-color",
        choices=COLOR_MODES,
        default="optimal",
        help="policy: paint each stroke in the colour that fits the target best under it (optimal, "
        "default) or in the policy's own colour",
    )
    parser.add_argument(
        "--max-pixels", type=int, default=MAX_PIXELS, help=f"refuse larger images (default {MAX_PIXELS})"
    )
    parser.add_argument("--device", default="cpu", help="torch device: cpu, cuda, or auto")
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: all cores when nothing else is running, else 1, so that "
        "painters run side by side do not oversubscribe the cores; 0: torch's default; see "
        "docs/painting.md, 'Both cores')",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="greedy: processes painting strips of the image side by side, from 5000 strokes on "
        "(default: as many as --threads; 1: one process; docs/painting.md, 'Both cores')",
    )
    parser.add_argument(
        "--k",
        type=int,
        default=None,
        help="greedy: random candidate strokes per stroke (default: the agent's)",
    )
    add_polish(parser)
    add_learned_search(parser)
    parser.add_argument(
        "--color-fraction",
        type=float,
        default=0.5,
        help="greedy-window: share of candidates with the optimal colour (greedy: all)",
    )
    parser.add_argument(
        "--scales", type=parse_scales, default=None, help="window scales, coarse to fine, e.g. 8,4,2,1"
    )
    parser.add_argument(
        "--scale-power",
        type=float,
        default=PainterConfig.scale_power,
        help="windowed agents: the stroke budget of scale s is in proportion to s^-POWER (default "
        f"{PainterConfig.scale_power:g}; 1 gives the coarse scales more: better for greedy-window near "
        "1000 strokes on 400 x 400, docs/painting.md 'The budget split')",
    )
    parser.add_argument(
        "--no-coarse-floor",
        action="store_true",
        help="windowed agents: split the budget by --scale-power alone (by default the coarsest scale "
        "gets at least the strokes to visit the canvas once, and budgets too low for that start at a "
        "coarser scale; docs/painting.md 'The budget split', 'Low budgets')",
    )
    parser.add_argument("--max-windows", type=int, default=256, help="windows painted per batch step")
    parser.add_argument("--window-steps", type=int, default=10, help="strokes per window at most")
    add_start(parser)
    parser.add_argument(
        "--threshold", type=float, default=1e-4, help="stop once the L2 loss (on [0, 1]) is under this"
    )
    parser.add_argument(
        "--medium",
        default=None,
        help="canvas backend: a brush name (round, soft, watercolor, bristle), 'mypaint' or "
        "'mypaint:<brush>' (default: the policy's training brush, else round)",
    )
    parser.add_argument(
        "--timelapse",
        choices=("gif", "mp4", "none"),
        default="gif",
        help="time-lapse of the strokes: timelapse.gif (default), timelapse.mp4 (needs PyAV: "
        "pip install av) or none",
    )
    parser.add_argument("--no-gif", action="store_true", help="no time-lapse (same as --timelapse none)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing output folder of an earlier painting (one holding its metrics.json)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="with --overwrite: replace --out even if the painter did not make it (never the input's "
        "folder or the current one)",
    )
    parser.add_argument(
        "--plateau",
        type=int,
        default=5000,
        help="end a scale when the loss has not improved by 0.1%% over this many strokes (more on "
        "large images; 0: never; default 5000)",
    )


def default_threads(
    loadavg: str | None = None,
    cores: int | None = None,
    *,
    since: load.CpuSample | None = None,
    now: load.CpuSample | None = None,
) -> int:
    """All cores when the machine is idle, else 1.

    Idle: the other processes kept less than half a core busy since ``since`` (a
    :func:`paint_rl.cli.load.sample`; ``paint-rl`` takes one when a command starts, so the
    stretch is the time torch takes to load) until ``now`` (default: now). Without such a sample
    (no ``/proc``, or too short a stretch): no other process is runnable right now
    (``/proc/loadavg``'s running count) and the one-minute load average is under half a core. Several painters started at once
    therefore each take one thread instead of oversubscribing the cores (with torch's default of
    one thread per core, painters sharing a loaded 2-core machine ran many times slower than with
    one thread each; ``docs/performance.md``). ``loadavg`` and ``cores`` replace what the machine
    reports.
    """
    cores = cores or os.cpu_count() or 1
    if cores == 1:
        return 1
    busy = load.other_cores_busy(since, now, cores)
    if busy is not None:
        return cores if busy < 0.5 else 1
    try:
        fields = (loadavg if loadavg is not None else Path("/proc/loadavg").read_text()).split()
        running = int(fields[3].split("/")[0]) - 1  # this process is one of the running
        load_1 = float(fields[0])
    except (OSError, ValueError, IndexError):
        try:
            running, load_1 = 0, os.getloadavg()[0]
        except OSError:
            return 1
    return cores if running <= 0 and load_1 < 0.5 else 1


def set_threads(args: argparse.Namespace) -> int:
    """Set torch's CPU threads for a command from its ``--threads`` (``None``: :func:`default_threads`
    over the stretch since the command started, ``args.cpu_start``; 0: torch's own default, left
    as it is); returns the number asked for (0 for torch's default)."""
    threads = getattr(args, "threads", None)
    if threads is None:
        threads = default_threads(since=getattr(args, "cpu_start", None))
    if threads:
        torch.set_num_threads(threads)
    return threads


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: no CUDA device is available")
    return device


#: ``option -> (predicate, what it must be)``: checked before anything is loaded.
_RULES = {
    "strokes": (lambda v: v >= 0, ">= 0"),
    "threads": (lambda v: v >= 0, ">= 0"),
    "workers": (lambda v: v >= 1, ">= 1"),
    "max_pixels": (lambda v: v >= 1, ">= 1"),
    "k": (lambda v: v >= 1, ">= 1"),
    "color_fraction": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "max_windows": (lambda v: v >= 1, ">= 1"),
    "window_steps": (lambda v: v >= 1, ">= 1"),
    "threshold": (lambda v: v >= 0, ">= 0"),
    "plateau": (lambda v: v >= 0, ">= 0"),
    "scale_power": (lambda v: 0 <= v < float("inf"), "finite and >= 0"),
}


def check_arguments(args: argparse.Namespace) -> None:
    """Refuse out-of-range options with one ``ValueError`` naming the option."""
    for key, (ok, must) in _RULES.items():
        value = getattr(args, key)
        if value is None:  # the default: chosen later (threads from the load, k by the agent)
            continue
        if not ok(value) or value != value:  # value != value: NaN
            raise ValueError(f"--{key.replace('_', '-')} must be {must}, got {value}")
    if args.scales is not None and (not args.scales or min(args.scales) < 1):
        raise ValueError(f"--scales must be positive integers, got {','.join(map(str, args.scales))}")
    if args.force and not args.overwrite:
        raise ValueError("--force only strengthens --overwrite; pass both")


def expand_inputs(inputs: list[str]) -> tuple[list[str], bool]:
    """The image files to paint: each input file as it is, each folder's images in its place
    (:func:`paint_rl.envs.data.image_files`); and whether they are several (more than one input,
    or a folder)."""
    files: list[str] = []
    folders = False
    for given in inputs:
        if Path(given).is_dir():
            files += [str(p) for p in image_files(given)]
            folders = True
        else:
            files.append(given)
    return files, folders or len(files) > 1


def output_folders(inputs: list[str], out: str | None, several: bool) -> list[Path]:
    """Each input's output folder: ``out`` for one input (default ``outputs/paint/<name>``), else
    (``several``) ``out/<name>`` (default ``outputs/paint``), ``<name>`` the file's name without
    its suffix; two inputs of the same name are refused (one would overwrite the other)."""
    if not several:
        return [Path(out) if out else Path("outputs/paint") / Path(inputs[0]).stem]
    parent = Path(out) if out else Path("outputs/paint")
    if parent.exists() and not parent.is_dir():
        raise ValueError(
            f"--out {parent}: is a file; with several inputs --out is the folder of their outputs"
        )
    seen: dict[str, int] = {}
    for i, source in enumerate(inputs):
        first = seen.setdefault(Path(source).stem, i)
        if first != i:
            raise ValueError(
                f"{inputs[first]} and {source}: both would paint into {parent / Path(source).stem}; "
                "paint them in separate runs with their own --out"
            )
    return [parent / Path(source).stem for source in inputs]


def run(args: argparse.Namespace) -> int:
    check_arguments(args)
    inputs, several = expand_inputs([str(v) for v in args.input] or [str(SAMPLE_IMAGE)])
    outs = output_folders(inputs, args.out, several)
    for out in outs:  # every folder checked before the first painting
        check_out_dir(out, inputs=tuple(inputs), overwrite=args.overwrite, force=args.force)
    threads = set_threads(args)
    # the whole-image search runs one process per core (strips) rather than one torch thread per
    # core: faster here (docs/painting.md, "Both cores"); --workers 1 keeps it in one process
    workers = (threads or os.cpu_count() or 1) if args.workers is None else args.workers
    device = _device(args.device)
    agent = _agent(args, device)  # a bad checkpoint ends the run before the first painting
    if not several:
        return _paint_one(args, inputs[0], outs[0], agent, device, workers)
    failed: list[str] = []
    for n, (source, out) in enumerate(zip(inputs, outs, strict=True), 1):
        log.info("image %d of %d: %s", n, len(inputs), source)
        if n > 1:  # a fresh agent: each painting is the one this image alone would get
            agent = _agent(args, device)
        try:
            status = _paint_one(args, source, out, agent, device, workers)
        except (ValueError, OSError) as exc:  # this image only: the others are still painted
            log.error("%s", exc)
            failed.append(source)
            continue
        if status == 130:
            rest = inputs[n:]
            if rest:
                log.warning("not painted after the interruption: %s", ", ".join(rest))
            return 130
    if failed:
        log.error(
            "painted %d of %d images; failed: %s", len(inputs) - len(failed), len(inputs), ", ".join(failed)
        )
        return 2
    return 0


def _agent(args: argparse.Namespace, device: torch.device):
    return make_agent(
        args.agent or ("policy" if args.checkpoint else "greedy"),
        checkpoint=args.checkpoint,
        seed=args.seed,
        device=device,
        k=args.k,
        color_fraction=args.color_fraction,
        policy_color=args.policy_color,
        proposals=getattr(args, "proposals", 1),
        temperature=getattr(args, "temperature", 1.0),
        sampling=getattr(args, "sampling", DEFAULT_SAMPLING),
        retries=getattr(args, "retries", 0),
        stop=getattr(args, "stop", DEFAULT_STOP),
        stop_ratio=getattr(args, "stop_ratio", None),
    )


def _paint_one(
    args: argparse.Namespace, source: str, out: Path, agent, device: torch.device, workers: int
) -> int:
    """Paint ``source`` into ``out``; the exit status (0, or 130 for Ctrl-C, the painting so far written)."""
    options = getattr(agent, "options", {})
    config = PainterConfig.for_policy(
        options,
        scales=args.scales,
        scale_power=args.scale_power,
        coarse_floor=not args.no_coarse_floor,
        max_windows=args.max_windows,
        window_steps=args.window_steps,
        start=args.start,
        loss_threshold=args.threshold,
        plateau_strokes=args.plateau,
        polish=args.polish,
    )
    medium = None
    spec = args.medium or options.get("brush")
    if spec is not None:  # made once the image is read, for its size
        extra = {} if spec.startswith("mypaint") else {"device": device}

        def medium(h: int, w: int):
            return make_medium(spec, h, w, **extra)

    metrics = paint_image(
        source,
        agent=agent,
        strokes=args.strokes,
        out_dir=out,
        seed=args.seed,
        config=config,
        device=device,
        max_pixels=args.max_pixels,
        medium=medium,
        progress=not args.no_progress,
        gif=False if args.no_gif else args.timelapse,
        workers=workers,
        keep_on_interrupt=True,  # Ctrl-C: the painting so far is written, exit 130
    )
    print(
        f"{out}: {metrics['strokes']} strokes in {metrics['seconds']:.1f} s | L2 {metrics['l2']:.5f} "
        f"({metrics['l2_255']:.1f} on 0-255) | PSNR {metrics['psnr']:.2f} dB | SSIM {metrics['ssim']:.3f} | "
        f"cumulative reward {metrics['cumulative_reward']:.2f}%"
    )
    if metrics.get("interrupted"):  # Ctrl-C: the painting so far was written, the status says so
        log.warning(
            "interrupted after %d of %d strokes: wrote the painting so far to %s",
            metrics["strokes"],
            args.strokes,
            out,
        )
        return 130
    return 0
