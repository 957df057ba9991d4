"""Hydra composition, smoke training, checkpoints, resume and the evaluate command."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException

from paint_rl.cli import evaluate as evaluate_cmd
from paint_rl.train import checkpoint as ckpt
from paint_rl.train.config import CONFIG_DIR, register_configs
from paint_rl.train.run import run
from paint_rl.train.session import Run

CONF = CONFIG_DIR
GROUPS = ("env", "model", "algo", "collector", "logger")

#: A run of a few hundred frames: 8 canvases, 64 frames per iteration, tiny benchmarks.
TINY = [
    "env.num_envs=8",
    "env.n_patches=64",
    "collector.frames_per_batch=64",
    "algo.total_frames=256",
    "algo.epochs=1",
    "algo.minibatch_size=32",
    "eval.n=4",
    "eval.max_steps=5",
    "eval.report_steps=[2,5]",
    "eval.every=2",
    "checkpoint_every=1",
    "logger.progress_bar=false",
]

register_configs()


@pytest.fixture(scope="session")
def image_dir(tmp_path_factory):
    """Small synthetic reference images on disk: fast to load, no dependence on data outside the repository."""
    from PIL import Image

    from tests.conftest import synthetic_images

    folder = tmp_path_factory.mktemp("images")
    for i, array in enumerate(synthetic_images(3, size=64, seed=7)):
        Image.fromarray(array).save(folder / f"img{i}.png")
    return folder


@pytest.fixture(scope="session")
def make_cfg(image_dir):
    """``make_cfg(out_dir, *overrides)``: the composed config of a tiny run writing to ``out_dir``."""
    images = [f"env.references={image_dir}", f"eval.images={image_dir}"]

    def make(out_dir: Path, *overrides: str):
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config", overrides=[f"out_dir={out_dir}", *TINY, *images, *overrides])

    return make


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


@pytest.mark.parametrize("group", GROUPS)
def test_every_group_option_composes(group, tmp_path, make_cfg):
    assert options(group), f"conf/{group} has no options"
    for option in options(group):
        cfg = make_cfg(tmp_path, f"{group}={option}")
        assert cfg[group].name, f"{group}={option} composes without a name"
    # the schema's defaults fill what a file leaves out
    assert make_cfg(tmp_path, "model=cnn_shared").model.channels == 64


def test_misspelt_override_fails_naming_the_key(tmp_path, make_cfg):
    with pytest.raises(ConfigCompositionException) as info:
        make_cfg(tmp_path, "algo.lrr=0.1")
    assert "Key 'lrr' not in 'PPOConfig'" in str(info.value.__cause__)
    with pytest.raises(ConfigCompositionException) as info:
        make_cfg(tmp_path, "env.num_env=4")
    assert "Key 'num_env' not in 'EnvConfig'" in str(info.value.__cause__)
    with pytest.raises(ConfigCompositionException, match="seeed"):
        make_cfg(tmp_path, "seeed=1")
    with pytest.raises(ConfigCompositionException, match="algo/ppq"):
        make_cfg(tmp_path, "algo=ppq")
    with pytest.raises(ConfigCompositionException):  # wrong type, caught by the schema
        make_cfg(tmp_path, "algo.epochs=many")


def test_unknown_scheme_is_refused(tmp_path, make_cfg):
    cfg = make_cfg(tmp_path, "algo.name=nope")
    with pytest.raises(ValueError, match="unknown algo.name 'nope'"):
        run(cfg)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory, make_cfg):
    out = tmp_path_factory.mktemp("smoke")
    metrics = run(make_cfg(out))
    return out, metrics


def test_smoke_run_writes_metrics_and_checkpoint(smoke_run):
    out, metrics = smoke_run
    assert metrics["frames"] == 256
    assert metrics["iteration"] == 4
    for key in ("eval/benchmark1/score", "eval/benchmark2/score", "eval/benchmark2/score@2"):
        assert key in metrics
    scalars = out / "logs" / "scalars"
    for name in ("train/loss_objective", "train/loss_critic", "eval/benchmark1/score", "time/fps"):
        lines = (scalars / f"{name}.csv").read_text().strip().splitlines()
        assert lines, name
    assert len((scalars / "train/loss_objective.csv").read_text().strip().splitlines()) == 4
    data = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert data["frames"] == 256 and data["iteration"] == 4
    assert "algo:" in data["config"] and {"actor", "critic", "optimizer", "scheduler"} <= data.keys()


def test_load_policy_rebuilds_the_actor(smoke_run):
    out, _ = smoke_run
    actor, critic, cfg = ckpt.load_policy(out)
    assert cfg.env.layout == "stacked"
    obs = torch.rand(3, 12, 41, 41)
    from tensordict import TensorDict

    td = actor(TensorDict(observation=obs, batch_size=[3]))
    assert td["action"].shape == (3, 6) and td["action"].min() >= 0 and td["action"].max() <= 1
    assert critic(td)["state_value"].shape == (3, 1)


def test_incompatible_checkpoint_is_refused(smoke_run, tmp_path, make_cfg):
    out, _ = smoke_run
    with pytest.raises(ValueError, match=r"incompatible checkpoint.*observation shape"):
        Run(make_cfg(tmp_path, "env=paint_tiled", f"resume={out}"))
    with pytest.raises(ValueError, match=r"model.hidden 512 != 256"):
        Run(make_cfg(tmp_path, "model.hidden=256", f"resume={out}"))


def test_checkpoint_with_extra_non_weight_model_keys_loads(smoke_run, tmp_path):
    """A config of another version (an extra model option, another min_scale) keeps its weights usable."""
    from omegaconf import OmegaConf

    out, _ = smoke_run
    data = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    cfg = OmegaConf.create(data["config"])
    cfg.model.precision = "fp32"  # a key this version does not know
    cfg.model.min_scale = 0.01
    data["config"] = OmegaConf.to_yaml(cfg)
    path = tmp_path / "other_version.pt"
    ckpt.save_checkpoint(path, data)
    actor, _, loaded = ckpt.load_policy(path)
    assert loaded.model.precision == "fp32"
    # but another network shape is still refused
    cfg.model.hidden = 256
    data["config"] = OmegaConf.to_yaml(cfg)
    ckpt.save_checkpoint(path, data)
    with pytest.raises(ValueError, match=r"model.hidden 512 != 256"):
        ckpt.load_policy(path)


def test_checkpoint_that_is_not_ours_is_refused(tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"weights": torch.zeros(2)}, bad)
    with pytest.raises(ValueError, match="not a paint_rl checkpoint"):
        ckpt.load_checkpoint(bad)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a pickle")
    with pytest.raises(ValueError, match="not a loadable"):
        ckpt.load_checkpoint(junk)
    with pytest.raises(FileNotFoundError, match="no checkpoints/last.pt"):
        ckpt.find_checkpoint(tmp_path)


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "c" / "last.pt"
    ckpt.save_checkpoint(path, {"frames": 1})

    def broken_save(obj, fh):
        fh.write(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        ckpt.save_checkpoint(path, {"frames": 2})
    monkeypatch.undo()
    assert ckpt.load_checkpoint(path)["frames"] == 1
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]


def test_checkpoints_get_the_permissions_of_any_new_file(tmp_path):
    """Not the owner-only mode of the temporary file they are written through: an exported policy
    in a shared install must be readable by its other users."""
    import os

    old = os.umask(0o022)
    try:
        path = ckpt.save_checkpoint(tmp_path / "shared.pt", {"frames": 1})
        assert path.stat().st_mode & 0o777 == 0o644
        os.umask(0o077)
        path = ckpt.save_checkpoint(tmp_path / "private.pt", {"frames": 1})
        assert path.stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


class Killed(Exception):
    pass


def test_stopped_and_resumed_run_reaches_the_same_budget(tmp_path, monkeypatch, make_cfg):
    whole = run(make_cfg(tmp_path / "whole", "eval.every=0", "eval.at_start=false"))

    original = Run.on_iteration

    def stop_after_two(self, state, metrics):
        original(self, state, metrics)
        if state.iteration == 2:
            raise Killed

    monkeypatch.setattr(Run, "on_iteration", stop_after_two)
    with pytest.raises(Killed):
        run(make_cfg(tmp_path / "first", "eval.every=0", "eval.at_start=false"))
    monkeypatch.undo()
    assert torch.load(tmp_path / "first" / "checkpoints" / "last.pt", weights_only=True)["frames"] == 128

    resumed = run(
        make_cfg(tmp_path / "second", "eval.every=0", "eval.at_start=false", f"resume={tmp_path / 'first'}")
    )
    assert resumed["frames"] == whole["frames"] == 256
    assert resumed["iteration"] == whole["iteration"] == 4
    a = torch.load(tmp_path / "whole" / "checkpoints" / "last.pt", weights_only=True)
    b = torch.load(tmp_path / "second" / "checkpoints" / "last.pt", weights_only=True)
    assert a["scheduler"]["last_epoch"] == b["scheduler"]["last_epoch"] == 4
    # only the 2 resumed iterations were logged by the second process
    lines = (tmp_path / "second" / "logs" / "scalars" / "train" / "loss_objective.csv").read_text()
    assert len(lines.strip().splitlines()) == 2


def test_wall_clock_budget_stops_the_run(tmp_path, make_cfg):
    metrics = run(make_cfg(tmp_path, "algo.max_minutes=0.0", "eval.every=0", "eval.at_start=false"))
    assert metrics["frames"] == 0


def test_evaluate_command_on_a_tiny_benchmark(smoke_run, tmp_path, image_dir):
    out, _ = smoke_run
    parser = argparse.ArgumentParser()
    evaluate_cmd.add_arguments(parser)
    target = tmp_path / "eval.json"
    # one thread for both runs: the default follows the machine's load, which may change between
    # them (and with it the JSON's "threads" and the scores' float rounding)
    common = ["--n", "6", "--max-steps", "8", "--images", str(image_dir), "--threads", "1"]
    args = parser.parse_args([str(out), "--out", str(target), *common])
    assert evaluate_cmd.run(args) == 0
    report = json.loads(target.read_text())
    assert report["n"] == 6
    for who in ("policy", "random"):
        for b in ("benchmark1", "benchmark2"):
            score = report[who][f"{b}/score"]
            assert -100.0 <= score <= 100.0
            assert 1 <= report[who][f"{b}/length"] <= 8
            assert report[who][f"{b}/score@8"] == score
    # the same command gives the same numbers: fixed sets, deterministic policy, seeded baseline
    again = tmp_path / "again.json"
    evaluate_cmd.run(parser.parse_args([str(out), "--out", str(again), *common]))
    repeat = json.loads(again.read_text())
    assert set(repeat.pop("seconds")) == set(report.pop("seconds")) == {"1"}  # timings differ run to run
    assert repeat == report


def test_missing_logger_package_is_a_clear_error(tmp_path, make_cfg):
    import importlib.util

    from paint_rl.train.builders import build_logger

    if importlib.util.find_spec("tensorboard") is not None:
        pytest.skip("tensorboard is installed")
    with pytest.raises(ValueError, match="logger=tensorboard needs the 'tensorboard' package"):
        build_logger(make_cfg(tmp_path, "logger=tensorboard"), str(tmp_path))


@pytest.mark.slow
def test_train_py_sweep_runs_each_seed(tmp_path, image_dir):
    """``python train.py -m seed=0,1`` runs one job per seed, each with its own folder and checkpoint."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    cmd = [
        sys.executable,
        "train.py",
        "-m",
        "algo=ppo",
        "seed=0,1",
        *TINY,
        "algo.total_frames=128",
        f"env.references={image_dir}",
        f"eval.images={image_dir}",
        f"hydra.sweep.dir={tmp_path}",
    ]
    subprocess.run(cmd, cwd=root, check=True, capture_output=True, timeout=600)
    runs = sorted(p.parent.parent for p in tmp_path.glob("*/checkpoints/last.pt"))
    assert [p.name for p in runs] == ["0", "1"]
    seeds = [torch.load(p / "checkpoints/last.pt", weights_only=True)["config"] for p in runs]
    assert "seed: 0" in seeds[0] and "seed: 1" in seeds[1]


def test_env_schema_defaults_are_the_code_defaults():
    """Every ``EnvConfig`` field is a ``make_env`` / ``PaintSim`` parameter with the same default."""
    import dataclasses
    import inspect

    from paint_rl.envs.painting_env import make_env
    from paint_rl.envs.sim import PaintSim
    from paint_rl.train.config import EnvConfig

    params = {**inspect.signature(PaintSim).parameters, **inspect.signature(make_env).parameters}
    params["num_envs"] = params.pop("batch_size")
    for f in dataclasses.fields(EnvConfig):
        if f.name == "name":
            continue
        assert f.name in params, f"EnvConfig.{f.name} is no parameter of make_env or PaintSim"
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        assert default == params[f.name].default, (
            f"EnvConfig.{f.name}: {default!r} vs {params[f.name].default!r}"
        )


def test_resume_in_the_same_folder_logs_each_iteration_once(tmp_path, monkeypatch, make_cfg):
    """Iterations logged after the last checkpoint of a killed segment are not logged twice."""
    original = Run.on_iteration

    def stop_after_three(self, state, metrics):
        original(self, state, metrics)
        if state.iteration == 3:
            raise Killed

    common = ("eval.every=0", "eval.at_start=false", "checkpoint_every=2")
    monkeypatch.setattr(Run, "on_iteration", stop_after_three)
    with pytest.raises(Killed):
        run(make_cfg(tmp_path / "run", *common))
    monkeypatch.undo()
    csv = tmp_path / "run" / "logs" / "scalars" / "train" / "loss_objective.csv"
    assert len(csv.read_text().splitlines()) == 3  # iteration 3 was logged, its checkpoint never written
    run(make_cfg(tmp_path / "run", *common, f"resume={tmp_path / 'run'}"))
    steps = [int(float(line.split(",")[0])) for line in csv.read_text().splitlines()]
    assert steps == [64, 128, 192, 256]
