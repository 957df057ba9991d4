"""Argument types shared by the sub-commands: counts checked by argparse, so a bad value is a usage error."""

from __future__ import annotations

import argparse

__all__ = ["add_learned_search", "count", "non_negative", "positive"]


def count(minimum: int):
    """An argparse ``type``: an integer ``>= minimum`` (argparse exits 2 naming the option otherwise)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def positive(text: str) -> float:
    """An argparse ``type``: a number ``> 0``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:  # also refuses NaN
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def non_negative(text: str) -> float:
    """An argparse ``type``: a number ``>= 0``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0:  # also refuses NaN
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def add_learned_search(parser: argparse.ArgumentParser) -> None:
    """``--proposals K``, ``--temperature T``, ``--sampling`` and ``--retries R`` of the policy's learned search,
    and ``--stop`` (when a window is retired) (``paint``, ``table3``)."""
    from paint_rl.painter.agents import (
        DEFAULT_PROPOSALS,
        DEFAULT_RETRIES,
        DEFAULT_SAMPLING,
        DEFAULT_STOP,
        DEFAULT_STOP_RATIO,
        DEFAULT_TEMPERATURE,
        STOP_RULES,
    )

    parser.add_argument(
        "--proposals",
        type=count(1),
        default=DEFAULT_PROPOSALS,
        help=f"policy: paint the best of K policy proposals, scored exactly (default {DEFAULT_PROPOSALS}, "
        "the best quality per second in bench/proposals.py; 1: the deterministic policy)",
    )
    parser.add_argument(
        "--temperature",
        type=positive,
        default=DEFAULT_TEMPERATURE,
        help=f"policy: the proposals are drawn with the policy's scale times this (default "
        f"{DEFAULT_TEMPERATURE:g}, chosen on validation patches of the training images; docs/search.md)",
    )
    add_sampling(parser, DEFAULT_SAMPLING)
    parser.add_argument(
        "--retries",
        type=count(0),
        default=DEFAULT_RETRIES,
        help=f"policy, K > 1: where no proposal lowers the window's loss, score K fresh ones, up to R "
        f"times (default {DEFAULT_RETRIES}: off; docs/search.md)",
    )
    parser.add_argument(
        "--stop",
        choices=STOP_RULES,
        default=DEFAULT_STOP,
        help=f"policy: retire a window once its chosen stroke would gain less than --stop-ratio times "
        f"the batch's mean gain (gain: that stroke is not painted, the critic not run), or once the "
        f"critic predicts a negative return (critic: the paper's rule) (default {DEFAULT_STOP}; "
        "docs/painting.md)",
    )
    parser.add_argument(
        "--stop-ratio",
        type=non_negative,
        default=None,
        help=f"policy (--stop gain) and greedy-window: paint a window's stroke only if it gains at "
        f"least this share of the batch's mean gain (default: {DEFAULT_STOP_RATIO:g} for the policy, "
        "chosen on the training images; 0, the search as it was, for greedy-window; docs/painting.md)",
    )


def add_sampling(parser: argparse.ArgumentParser, default: str) -> None:
    """``--sampling`` of the learned search's proposals (``paint``, ``table3``, ``evaluate``)."""
    from paint_rl.learn.search_bc import SAMPLINGS

    parser.add_argument(
        "--sampling",
        choices=SAMPLINGS,
        default=default,
        help=f"policy, K > 1: draw the K - 1 samples independently (iid) or in antithetic pairs along "
        f"orthonormal directions (orthogonal) (default {default}; docs/search.md)",
    )


def add_start(parser: argparse.ArgumentParser) -> None:
    """``--start`` (:attr:`paint_rl.painter.painter.PainterConfig.start`) (``paint``, ``table3``)."""
    from paint_rl.painter.painter import START_CHOICES, PainterConfig

    parser.add_argument(
        "--start",
        choices=START_CHOICES,
        default=PainterConfig.start,
        help="windowed agents: where the brush starts in a new window, at a pixel drawn by its squared "
        f"error or uniformly (as in training) (default {PainterConfig.start}; docs/painting.md)",
    )


def add_polish(parser: argparse.ArgumentParser) -> None:
    """``--polish STEPS`` (:class:`paint_rl.painter.painter.PainterConfig`'s ``polish``)."""
    parser.add_argument(
        "--polish",
        type=count(0),
        default=None,
        metavar="STEPS",
        help="after painting, refine all strokes together for STEPS gradient steps (about 0.4 s a "
        "step for 1000 strokes on 400 x 400; 0: off; default: up to 60 for the greedy search up to "
        "2000 strokes, fewer on large images, else off; docs/painting.md, 'Polish')",
    )
