"""Every training value is checked before the run (issue 14, item 7) and resume keeps the budgets (item 4)."""

from __future__ import annotations

import pytest
import torch

from paint_rl.train import checkpoint as ckpt
from paint_rl.train.run import run
from paint_rl.train.session import Run
from paint_rl.train.validation import validate
from tests import test_train
from tests.test_train import TINY

image_dir = test_train.image_dir  # the tiny-run fixtures
make_cfg = test_train.make_cfg

#: (override, the key the message must name, a piece of the message)
BAD = [
    ("algo.minibatch_size=-32", "algo.minibatch_size", ">= 1"),
    ("algo.minibatch_size=0", "algo.minibatch_size", ">= 1"),
    ("algo.minibatch_size=128", "algo.minibatch_size", "exceeds collector.frames_per_batch"),
    ("algo.epochs=0", "algo.epochs", ">= 1"),
    ("algo.gamma=2", "algo.gamma", "in [0, 1]"),
    ("algo.lmbda=-0.1", "algo.lmbda", "in [0, 1]"),
    ("algo.lr=0", "algo.lr", "> 0"),
    ("algo.total_frames=-5", "algo.total_frames", ">= 0"),
    ("algo.max_minutes=-1", "algo.max_minutes", ">= 0"),
    ("algo.loss_critic_type=l3", "algo.loss_critic_type", "one of"),
    ("env.canvas_size=3", "env.canvas_size", ">= 16"),
    ("env.obs_size=20", "env.obs_size", ">= 36"),
    ("env.num_envs=0", "env.num_envs", ">= 1"),
    ("env.alpha=0", "env.alpha", "(0, 1]"),
    ("env.width_range=[5,1]", "env.width_range", "low <= high"),
    ("env.brush=crayon", "env.brush", "unknown brush"),
    ("env.layout=grid", "env.layout", "one of"),
    ("env.references=/no/such/folder", "env.references", "no such file"),
    ("collector.frames_per_batch=-64", "collector.frames_per_batch", ">= 1"),
    ("collector.frames_per_batch=60", "collector.frames_per_batch", "multiple of"),
    ("collector.name=threads", "collector.name", "one of"),
    ("seed=-1", "seed", "in [0, 4294967295]"),
    ("threads=0", "threads", ">= 1"),
    ("resume=/no/such/run", "resume", "no such checkpoint"),
    ("eval.n=0", "eval.n", ">= 1"),
    ("eval.report_steps=[0,5]", "eval.report_steps", ">= 1"),
    ("+algo.lerning_rate=1", "algo.lerning_rate", "unknown config key"),
    ("+extra=1", "extra", "unknown config key"),
    ("algo=ppo_ssl algo.rounds=0", "algo.rounds", ">= 1"),
    ("algo=ppo_ssl algo.ssl_batch_size=0", "algo.ssl_batch_size", ">= 1"),
    ("algo=bc algo.pairs=/no/pairs.pt", "algo.pairs", "no such file"),
    ("algo=search algo.search_gain_weight=-1", "algo.search_gain_weight", ">= 0"),
    ("algo=search algo.search_gain_hinge=-1", "algo.search_gain_hinge", ">= 0"),
    ("algo=search algo.search_near=-0.1", "algo.search_near", ">= 0"),
    ("algo=search algo.search_gain_margin=-0.1", "algo.search_gain_margin", ">= 0"),
    ("algo=search algo.search_bc_weight=-0.5", "algo.search_bc_weight", ">= 0"),
    ("algo=search algo.search_gain_scale=final", "algo.search_gain_scale", "one of"),
    ("model.fine_channels=-1", "model.fine_channels", ">= 0"),
    ("model=spatial model.fine_channels=8", "model.fine_channels", "cnn trunk"),
    ("model.prior=true", "model.prior", "not spatial"),
    ("model=spatial model.mix_kernel=2", "model.mix_kernel", "odd integer"),
    ("model=spatial model.mix_channels=-1", "model.mix_channels", ">= 0"),
    ("model.mix_kernel=1", "model.mix_kernel", "spatial actor's branch"),
    ("model.mix_channels=16", "model.mix_channels", "spatial actor's branch"),
    ("algo=search algo.search_cell_weight=-1", "algo.search_cell_weight", ">= 0"),
    ("algo=search algo.search_cell_temperature=-0.5", "algo.search_cell_temperature", ">= 0"),
    ("model.pick=8", "model.pick", "spatial mixture's cells"),
    ("model=spatial model.pick=-1", "model.pick", ">= 0"),
    (
        "algo=search algo.search_cell_weight=1 algo.search_gain_weight=1",
        "algo.search_cell_weight",
        "spatial mixture",
    ),
    (
        "algo=search model=spatial algo.search_cell_weight=1",
        "algo.search_cell_weight",
        "search_gain_weight > 0",
    ),
]


@pytest.mark.parametrize(("override", "key", "text"), BAD, ids=[b[0] for b in BAD])
def test_bad_value_is_refused_naming_the_key_before_anything_exists(override, key, text, tmp_path, make_cfg):
    out = tmp_path / "run"
    cfg = make_cfg(out, *override.split())
    with pytest.raises(ValueError) as info:
        validate(cfg)
    assert key in str(info.value) and text in str(info.value)
    with pytest.raises(ValueError):
        run(cfg)
    assert not out.exists(), "a run that never started left a run folder"


def test_the_default_and_tiny_configs_are_valid(tmp_path, make_cfg):
    for extra in (
        [],
        ["algo=ppo_ssl"],
        ["algo=ssl"],
        ["env=paint_tiled"],
        ["model=cnn_shared"],
        ["eval.max_steps=3"],
    ):
        validate(make_cfg(tmp_path, *extra))


def test_train_command_exits_2_and_leaves_no_run_folder(tmp_path, monkeypatch, image_dir):
    from paint_rl.cli.train import hydra_main

    monkeypatch.chdir(tmp_path)
    images = [f"env.references={image_dir}", f"eval.images={image_dir}"]
    with pytest.raises(SystemExit) as info:
        hydra_main([*TINY, *images, "algo.epochs=0", "hydra.run.dir=outputs/ppo/now"])
    assert info.value.code == 2
    assert not (tmp_path / "outputs").exists()


class Killed(Exception):
    pass


def test_resumed_run_keeps_the_wall_clock_budget_of_the_first_segment(tmp_path, monkeypatch, make_cfg):
    """A run whose time was spent before the kill does no more work after resume (item 4)."""
    quiet = ("eval.every=0", "eval.at_start=false")
    original = Run.on_iteration

    def stop_after_two(self, state, metrics):
        original(self, state, metrics)
        if state.iteration == 2:
            raise Killed

    monkeypatch.setattr(Run, "on_iteration", stop_after_two)
    with pytest.raises(Killed):
        run(make_cfg(tmp_path / "first", *quiet, "algo.max_minutes=1"))
    monkeypatch.undo()
    path = tmp_path / "first" / "checkpoints" / "last.pt"
    data = torch.load(path, weights_only=True)
    assert data["frames"] == 128
    data["elapsed"] = 61.0  # the first segment used up the minute
    ckpt.save_checkpoint(path, data)
    resumed = run(make_cfg(tmp_path / "second", *quiet, "algo.max_minutes=1", f"resume={tmp_path / 'first'}"))
    assert resumed["frames"] == 128, "the resumed segment was given a fresh wall-clock allowance"
    # with time left, the same checkpoint runs on to the frame budget
    data["elapsed"] = 1.0
    ckpt.save_checkpoint(path, data)
    resumed = run(make_cfg(tmp_path / "third", *quiet, "algo.max_minutes=1", f"resume={tmp_path / 'first'}"))
    assert resumed["frames"] == 256


def test_finished_checkpoint_resumed_with_another_scheme_trains_no_more(tmp_path, make_cfg):
    """A PPO run at the end of its budget, resumed with algo=ppo_ssl, adds no round (item 12)."""
    quiet = ("eval.every=0", "eval.at_start=false")
    first = run(make_cfg(tmp_path / "first", *quiet))
    assert first["frames"] == 256
    small = ("algo.ssl_episodes=8", "algo.ssl_num_envs=8", "algo.ssl_epochs=1", "algo.rounds=1")
    again = run(make_cfg(tmp_path / "again", *quiet, "algo=ppo_ssl", *small, f"resume={tmp_path / 'first'}"))
    assert again["frames"] == 256 and again["iteration"] == first["iteration"]


def test_resume_from_a_policy_export_or_a_nan_checkpoint_is_refused(tmp_path, make_cfg):
    """resume= goes through the painter's checks; a policy export cannot be resumed (item 10)."""
    quiet = ("eval.every=0", "eval.at_start=false")
    run(make_cfg(tmp_path / "first", *quiet, "algo.total_frames=64"))
    exported = ckpt.export_policy(tmp_path / "first", tmp_path / "policy.pt")
    with pytest.raises(ValueError, match="resume: .*policy export, not a training checkpoint"):
        run(make_cfg(tmp_path / "a", *quiet, f"resume={exported}"))
    assert not (tmp_path / "a").exists()
    path = tmp_path / "first" / "checkpoints" / "last.pt"
    data = torch.load(path, weights_only=True)
    key = next(iter(data["critic"]))
    data["critic"][key] = torch.full_like(data["critic"][key], float("nan"))
    ckpt.save_checkpoint(path, data)
    with pytest.raises(ValueError, match="resume: .*NaN or infinite weights"):
        run(make_cfg(tmp_path / "b", *quiet, f"resume={tmp_path / 'first'}"))
    assert not (tmp_path / "b").exists()
    with pytest.raises(ValueError, match="NaN or infinite weights"):  # Run itself checks too
        Run(make_cfg(tmp_path / "c", *quiet, f"resume={tmp_path / 'first'}"))
