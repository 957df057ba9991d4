"""Progress bars: redrawn in place on a terminal, whole lines now and then in a log file."""

from __future__ import annotations

import io
import sys

import torch

from paint_rl.render import progress
from paint_rl.render.progress import progress_bar


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_in_a_log_file_the_bar_writes_whole_lines_and_its_end(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    bar = progress_bar(500, "stroke", "painting")
    for _ in range(500):
        bar.update(1)
    bar.close()
    text = log.getvalue()
    assert "\r" not in text and text.endswith("\n")
    lines = text.splitlines()
    assert len(lines) <= 3  # the start, perhaps one more, the end: not one redraw per update
    assert lines[-1].startswith("painting: 100%") and "500/500" in lines[-1]


def test_in_a_log_file_a_line_comes_every_interval(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    monkeypatch.setattr(progress, "LOG_INTERVAL", 0.0)
    bar = progress_bar(4, "patch", "table3")
    for _ in range(4):
        bar.update(1)
    bar.close()
    counts = [line.split()[2] for line in log.getvalue().splitlines()]
    assert counts[0] == "0/4" and counts[-1] == "4/4" and len(counts) >= 5


def test_on_a_terminal_the_bar_redraws_in_place(monkeypatch):
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bar = progress_bar(3, "step", "polish")
    for _ in range(3):
        bar.update(1)
    bar.close()
    assert "\r" in term.getvalue() and "3/3" in term.getvalue()


def test_the_painters_bar_in_a_log(monkeypatch):
    from paint_rl.painter.agents import RandomAgent
    from paint_rl.painter.painter import Painter, PainterConfig

    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    target = torch.rand(3, 48, 48, generator=torch.Generator().manual_seed(0))
    Painter(RandomAgent(seed=0), PainterConfig(polish=0), seed=0, progress=True).paint(target, 60)
    text = log.getvalue()
    assert "\r" not in text
    assert text.splitlines()[-1].startswith("painting: 100%")
