"""The ``paint-rl`` command line: one small module per sub-command.

Each module named in :data:`COMMANDS` exposes ``add_arguments(parser)`` and ``run(args) -> int``;
only the module of the command being run is imported, so ``paint-rl --help`` answers without
loading torch. ``paint-rl train ...`` is the Hydra app of ``python train.py ...``
(:mod:`paint_rl.cli.train`): Hydra parses its arguments. ``ValueError`` and ``OSError`` raised by a
command (bad input) end it with a one-line message and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys
import threading

from paint_rl.cli import load

#: sub-command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "paint": (
        "paint_rl.cli.paint",
        "paint an image of any size (PNG, stroke list, SVG, time-lapse, metrics)",
    ),
    "train": (
        "paint_rl.cli.train",
        "train a painting agent (Hydra overrides, e.g. algo=ppo_ssl; the same app as train.py)",
    ),
    "evaluate": (
        "paint_rl.cli.evaluate",
        "score a checkpoint on the paper's two benchmarks (JSON, with a random baseline)",
    ),
    "export-policy": (
        "paint_rl.cli.export_policy",
        "keep only the policy of a training checkpoint (for shipping)",
    ),
    "table2": (
        "paint_rl.cli.table2",
        "the paper's Table 2 from a sweep of runs: schemes, random and greedy baselines, paper numbers",
    ),
    "table3": (
        "paint_rl.cli.table3",
        "the paper's Table 3: paint 400 x 400 patches with 1000 strokes (policy, greedy, random; paper rows)",
    ),
    "demo": ("paint_rl.cli.demo", "paint random strokes and write pictures of the env and its observations"),
}


def _command_in(argv: list[str]) -> str | None:
    """The sub-command named in ``argv`` (its first non-option word), if any."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(command: str | None = "*") -> argparse.ArgumentParser:
    """The parser with the options of ``command`` only (``"*"``: every command's; ``None``: none)."""
    parser = argparse.ArgumentParser(prog="paint-rl", description="Learning to paint (LPaintB) on TorchRL.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if command in ("*", name):
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # the machine's CPU times before the command's imports: a command can tell how busy the other
    # processes kept the cores since then (args.cpu_start; paint_rl.cli.load.other_cores_busy)
    cpu_start = load.sample()
    command = _command_in(argv)
    if command == "train":  # Hydra owns the arguments after "train"
        try:
            from paint_rl.cli.train import hydra_main

            return hydra_main(argv[argv.index("train") + 1 :])
        except KeyboardInterrupt:  # during imports or composition (the run itself maps it too)
            logging.getLogger("paint_rl").error("interrupted")
            return 130
    parser = build_parser(command if command in COMMANDS else None)  # --help: no imports
    args = parser.parse_args(argv)
    args.cpu_start = cpu_start
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        from paint_rl.cli.allocator import tune_allocator

        tune_allocator()  # freed batch tensors stay in the heap (paint_rl.cli.allocator)
        module = importlib.import_module(args._module)  # inside: Ctrl-C while torch loads is exit 130 too
        return int(module.run(args) or 0)
    except (ValueError, OSError) as exc:  # bad input: a clear message and a non-zero status
        logging.getLogger("paint_rl").error("%s", exc)
        return 2
    except KeyboardInterrupt:
        logging.getLogger("paint_rl").error("interrupted")
        return 130


#: commands after which the console script ends the process without the interpreter's shutdown
#: (with torch loaded, tearing the interpreter down takes about half a second on this CPU); they
#: join their worker processes and close their files before they return
FAST_EXIT = frozenset({"paint"})


def entry() -> None:
    """The ``paint-rl`` console script (and ``python -m paint_rl.cli``): :func:`main`, then exit
    with its status. After a command of :data:`FAST_EXIT` that returned, logging and the standard
    streams are flushed and the process ends at once (``os._exit``), skipping the slow teardown of
    the imported modules; an exception still ends it the usual way.

    Those commands draw their progress bars under a thread lock: tqdm's default lock holds a named
    multiprocessing semaphore (torchrl's import makes "spawn" the start method, so the semaphore
    is tracked by a resource-tracker process) that only the interpreter's shutdown would unlink,
    and ``os._exit`` would leave the tracker to warn of a leak. No bar is drawn by a worker."""
    argv = sys.argv[1:]
    fast = _command_in(argv) in FAST_EXIT
    if fast:
        from tqdm import tqdm

        tqdm.set_lock(threading.RLock())
    code = main(argv)
    if fast:
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe: nothing more to say
                stream.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
