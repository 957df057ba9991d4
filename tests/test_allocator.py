"""paint_rl.cli.allocator: glibc's mallopt settings for the commands, and the ways a user keeps glibc's own."""

from __future__ import annotations

import logging
import subprocess
import sys

import pytest
from omegaconf import OmegaConf

from paint_rl.cli import allocator
from paint_rl.cli.allocator import tune_allocator

GLIBC = allocator._glibc() is not None


@pytest.fixture
def clean_env(monkeypatch):
    for name in ("PAINT_RL_MALLOC", *allocator._USER_KNOBS):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


@pytest.mark.skipif(not GLIBC, reason="the C library is not glibc")
def test_sets_the_options_on_glibc(clean_env):
    assert tune_allocator() is True


@pytest.mark.parametrize(
    "name, value",
    [
        ("PAINT_RL_MALLOC", "default"),
        ("MALLOC_TOP_PAD_", "131072"),
        ("MALLOC_MMAP_THRESHOLD_", "131072"),
        ("MALLOC_TRIM_THRESHOLD_", "131072"),
        ("GLIBC_TUNABLES", "glibc.malloc.top_pad=0"),
    ],
)
def test_the_users_own_setting_is_left_alone(clean_env, name, value):
    clean_env.setenv(name, value)
    assert tune_allocator() is False


def test_an_unknown_setting_warns_and_changes_nothing(clean_env, caplog):
    clean_env.setenv("PAINT_RL_MALLOC", "fast")
    with caplog.at_level(logging.WARNING, logger="paint_rl.cli.allocator"):
        assert tune_allocator() is False
    assert "PAINT_RL_MALLOC=fast" in caplog.text


def test_without_glibc_nothing_is_called(clean_env, monkeypatch):
    monkeypatch.setattr(allocator, "_glibc", lambda: None)
    assert tune_allocator() is False


@pytest.mark.skipif(not GLIBC, reason="the C library is not glibc")
def test_a_command_runs_with_the_allocator_tuned(tmp_path):
    """``paint-rl`` tunes malloc before the command (debug log), and the command still works."""
    out = subprocess.run(
        [sys.executable, "-m", "paint_rl.cli", "-v", "demo", "--out", str(tmp_path / "demo")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    for name, (_, value) in allocator.MALLOC_OPTIONS.items():
        assert f"mallopt({name}, {value}): set" in out.stderr


def test_each_training_job_tunes_its_own_process(monkeypatch):
    """The training task itself tunes malloc: a sweep's joblib launcher runs each job in a worker
    process that never went through ``hydra_main``."""
    import paint_rl.train.run as train_run
    from paint_rl.cli.train import train_app

    calls = []
    monkeypatch.setattr(allocator, "tune_allocator", lambda: calls.append("tuned") or True)
    monkeypatch.setattr(train_run, "run", lambda cfg: calls.append("run") or {"eval/benchmark2/score": 1.5})
    assert train_app(OmegaConf.create({})) == 1.5  # Hydra passes a given config through to the task
    assert calls == ["tuned", "run"]
