"""bench/channels_last.py: both layouts are timed on the same network and agree."""

from __future__ import annotations

import torch

from bench.channels_last import LAYOUTS, forward_rows, trunks, with_layout
from paint_rl.learn.models import make_models


def test_the_copies_have_each_layout_and_the_original_is_untouched():
    actor, _ = make_models((12, 41, 41))
    for name, fmt in LAYOUTS.items():
        copy = with_layout(actor, fmt)
        assert trunks(copy) and all(t.memory_format is fmt for t in trunks(copy)), name
    assert all(t.memory_format is torch.channels_last for t in trunks(actor))
    convs = [
        m
        for m in with_layout(actor, torch.channels_last, keep=True).modules()
        if isinstance(m, torch.nn.Conv2d)
    ]
    assert convs and all(c.weight.is_contiguous(memory_format=torch.channels_last) for c in convs)
    assert all(p.is_contiguous() for p in actor.parameters())  # the original keeps its NCHW weights


def test_forward_rows_time_both_layouts_of_one_network():
    actor, _ = make_models((12, 41, 41))
    net = actor.module[0].module
    rows = forward_rows(net, [3], reps=2, iters=1, seed=0)
    (row,) = rows
    assert row["nchw_ms"] > 0 and row["channels_last_ms"] > 0 and row["kept_ms"] > 0
    assert row["kept_identical"] is True
    assert row["relative_difference"] < 1e-4
