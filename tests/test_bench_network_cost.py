"""bench/network_cost.py: multiply-adds counted through every layer, option parsing, a timing."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # as the benches run: _report
from network_cost import multiply_adds, parse_batches, parse_shapes, time_calls  # noqa: E402


def test_multiply_adds_count_the_channels_last_convolutions():
    import torch

    from paint_rl.learn.models import keep_channels_last, make_actor

    shape = (12, 41, 41)
    actor = keep_channels_last(make_actor(shape, channels=8, hidden=64))
    # by hand: conv 12->8 8x8/4 on 41 px -> 9 x 9; 8->8 4x4/2 -> 3 x 3; 8->8 3x3 -> 1 x 1; fc 8 -> 64; head 64 -> 12
    by_hand = 81 * 8 * 12 * 64 + 9 * 8 * 8 * 16 + 1 * 8 * 8 * 9 + 8 * 64 + 64 * 12
    assert multiply_adds(actor, shape) == by_hand
    obs = torch.rand(2, *shape)
    assert time_calls(actor, obs, calls=2, repeats=1) > 0


def test_options_are_parsed_or_refused():
    assert parse_shapes("16x128,8x64") == [(16, 128), (8, 64)]
    assert parse_batches("1,2, 8") == [1, 2, 8]
    for bad in ("16", "0x8", "axb", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_shapes(bad)
    for bad in ("0", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_batches(bad)
