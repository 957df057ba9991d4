"""Ctrl-C while painting keeps the painting so far: windowed agents, the whole-image search (one
process and strips), the polish, and ``paint-rl paint`` (exit 130, outputs written)."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest
import torch
from PIL import Image

from paint_rl.cli import main
from paint_rl.painter import polish as polish_module
from paint_rl.painter.agents import RandomAgent
from paint_rl.painter.interrupt import StopRequest
from paint_rl.painter.painter import Painter, PainterConfig
from paint_rl.painter.stroke_search import StrokeSearch


@pytest.fixture(autouse=True)
def _ctrl_c_interrupts():
    """Ctrl-C raising ``KeyboardInterrupt``, as in a terminal, even where this suite runs with SIGINT
    ignored (started in the background by a shell)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_an_ignored_sigint_stays_ignored():
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stop = StopRequest()
    with stop.on_sigint():
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        _ctrl_c()  # ignored: no stop requested, nothing raised
        assert not stop()
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def _ctrl_c(pid: int | None = None) -> None:
    """Ctrl-C to ``pid``, or to this thread (its handler has run when this returns; ``os.kill`` of
    this process may hand the signal to another thread, and the handler run only later)."""
    if pid is None:
        signal.raise_signal(signal.SIGINT)
    else:
        os.kill(pid, signal.SIGINT)


def _target(h: int, w: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(3, h // 8 + 1, w // 8 + 1, generator=g)
    return torch.nn.functional.interpolate(coarse[None], size=(h, w), mode="bilinear")[0].clamp(0, 1)


class _CtrlCAgent(RandomAgent):
    """A random agent whose ``after``-th call is followed by a Ctrl-C."""

    def __init__(self, after: int):
        super().__init__(seed=0)
        self.after, self.calls = after, 0

    def act(self, windows, decoder):
        self.calls += 1
        if self.calls == self.after:
            _ctrl_c()
        return super().act(windows, decoder)


def test_stop_request_takes_the_first_ctrl_c_and_gives_the_second_back():
    before = signal.getsignal(signal.SIGINT)
    stop = StopRequest()
    with stop.on_sigint():
        assert not stop()
        _ctrl_c()
        assert stop()
        with pytest.raises(KeyboardInterrupt):  # the second one interrupts as usual
            _ctrl_c()
    assert signal.getsignal(signal.SIGINT) is before


def test_a_windowed_painting_stops_after_the_step_and_keeps_its_strokes():
    before = signal.getsignal(signal.SIGINT)
    agent = _CtrlCAgent(after=3)
    painter = Painter(agent, PainterConfig(polish=0), seed=0, keep_on_interrupt=True)
    result = painter.paint(_target(96, 128), 10_000)
    assert result.interrupted and result.metrics()["interrupted"] is True
    assert agent.calls == 3  # the step in progress was finished, no other one began
    assert 0 < len(result.strokes) == painter.count < 10_000
    assert torch.equal(result.strokes.render(), result.image)  # the strokes are the painting
    assert signal.getsignal(signal.SIGINT) is before
    again = Painter(RandomAgent(seed=0), PainterConfig(polish=0), seed=0).paint(_target(96, 128), 50)
    assert not again.interrupted and len(again.strokes) == 50


def test_by_default_ctrl_c_interrupts_and_stop_still_works():
    with pytest.raises(KeyboardInterrupt):  # a loop over paintings stops, as it always did
        Painter(_CtrlCAgent(after=3), PainterConfig(polish=0), seed=0).paint(_target(96, 128), 10_000)

    class Stopping(RandomAgent):
        def act(self, windows, decoder):
            self.calls = getattr(self, "calls", 0) + 1
            if self.calls == 3:
                painter.stop()
            return super().act(windows, decoder)

    painter = Painter(Stopping(seed=0), PainterConfig(polish=0), seed=0)
    result = painter.paint(_target(96, 128), 10_000)
    assert result.interrupted and 0 < len(result.strokes) < 10_000
    assert torch.equal(result.strokes.render(), result.image)


def test_the_whole_image_search_stops_between_steps(monkeypatch):
    step = StrokeSearch._step
    calls = {"n": 0}

    def step_then_ctrl_c(self, *args):
        calls["n"] += 1
        out = step(self, *args)
        if calls["n"] == 2:
            _ctrl_c()
        return out

    monkeypatch.setattr(StrokeSearch, "_step", step_then_ctrl_c)
    result = Painter(config=PainterConfig(polish=0), seed=0, keep_on_interrupt=True).paint(
        _target(96, 128), 100_000
    )
    assert result.interrupted and calls["n"] == 2
    assert 0 < len(result.strokes) < 100_000
    assert torch.equal(result.strokes.render(), result.image)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="strips need fork")
def test_strips_stop_early_and_their_strokes_are_the_painting(monkeypatch):
    step = StrokeSearch._step
    parent = os.getpid()
    calls = {"n": 0}

    def step_then_ctrl_c(self, *args):  # in the first strip's process: Ctrl-C to the parent
        calls["n"] += 1
        out = step(self, *args)
        if calls["n"] == 2 and os.getpid() != parent and self.offset.tolist() == [0, 0]:
            _ctrl_c(parent)
        return out

    monkeypatch.setattr(StrokeSearch, "_step", step_then_ctrl_c)
    painter = Painter(config=PainterConfig(polish=0), seed=0, workers=2, keep_on_interrupt=True)
    result = painter.paint(_target(200, 400), 200_000)
    assert painter.strips == 2 and result.interrupted
    assert 0 < len(result.strokes) < 200_000
    assert torch.equal(result.strokes.render(), result.image)


def test_a_ctrl_c_in_the_polish_keeps_the_painting_unpolished(monkeypatch):
    real = polish_module.polish

    def polish_with_ctrl_c(*args, on_step=None, **kwargs):
        def step(*a):
            _ctrl_c()
            on_step(*a)

        return real(*args, on_step=step, **kwargs)

    target = _target(96, 128)
    plain = Painter(config=PainterConfig(polish=0), seed=0).paint(target, 300)
    monkeypatch.setattr(polish_module, "polish", polish_with_ctrl_c)
    painter = Painter(config=PainterConfig(polish=20), seed=0, keep_on_interrupt=True)
    result = painter.paint(target, 300)
    assert result.interrupted and painter.polished == 0
    assert torch.equal(result.image, plain.image) and len(result.strokes) == len(plain.strokes)


def test_paint_command_writes_the_painting_so_far_and_exits_130(tmp_path, monkeypatch):
    image = tmp_path / "photo.png"
    Image.fromarray((_target(96, 128).permute(1, 2, 0).numpy() * 255).astype(np.uint8)).save(image)
    act = RandomAgent.act
    calls = {"n": 0}

    def act_then_ctrl_c(self, windows, decoder):
        calls["n"] += 1
        if calls["n"] == 3:
            _ctrl_c()
        return act(self, windows, decoder)

    monkeypatch.setattr(RandomAgent, "act", act_then_ctrl_c)
    out = tmp_path / "out"
    argv = ["paint", str(image), "--agent", "random", "--strokes", "100000", "--out", str(out)]
    code = main([*argv, "--threads", "1", "--no-progress", "--no-gif"])
    assert code == 130
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] is True and 0 < metrics["strokes"] < 100_000
    assert (out / "painting.png").is_file() and (out / "strokes.npz").is_file()


def test_ctrl_c_in_a_run_of_several_images_keeps_those_painted(tmp_path, monkeypatch, caplog):
    """Ctrl-C while the second of three images is painted: the first is whole, the second is
    written as far as it got, the third is not started and named; exit 130."""
    images = []
    for name in ("a", "b", "c"):
        images.append(tmp_path / f"{name}.png")
        Image.fromarray((_target(64, 80).permute(1, 2, 0).numpy() * 255).astype(np.uint8)).save(images[-1])
    act = RandomAgent.act
    calls = {"n": 0}

    def act_then_ctrl_c(self, windows, decoder):
        calls["n"] += 1
        if calls["n"] == 1 and str(images[1]) in caplog.text:  # the first step of the second image
            _ctrl_c()
        return act(self, windows, decoder)

    monkeypatch.setattr(RandomAgent, "act", act_then_ctrl_c)
    monkeypatch.setattr(RandomAgent, "__init__", _count_agents(RandomAgent.__init__, calls))
    out = tmp_path / "out"
    argv = ["paint", *map(str, images), "--agent", "random", "--strokes", "200", "--out", str(out)]
    with caplog.at_level("INFO"):
        code = main([*argv, "--threads", "1", "--no-progress", "--no-gif"])
    assert code == 130
    first = json.loads((out / "a" / "metrics.json").read_text())
    second = json.loads((out / "b" / "metrics.json").read_text())
    assert first["interrupted"] is False and first["strokes"] == 200
    assert second["interrupted"] is True and second["strokes"] < 200
    assert not (out / "c").exists() and "not painted after the interruption" in caplog.text
    assert str(images[2]) in caplog.text


def _count_agents(init, calls):
    def counted(self, *args, **kwargs):
        calls["n"] = 0  # each image's agent counts its own steps
        init(self, *args, **kwargs)

    return counted
