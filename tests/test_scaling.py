"""Collector backends (single, multiprocess, Ray), the joblib sweep launcher and the device checks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from paint_rl.train.builders import build_env, build_models, check_device
from paint_rl.train.collectors import EnvMaker, build_collector, worker_seed
from paint_rl.train.config import CONFIG_DIR, register_configs
from paint_rl.train.run import run
from tests.extras import needs

ROOT = Path(__file__).resolve().parents[1]
CONF = CONFIG_DIR

#: A run of a few hundred frames on 4 canvases per worker, with tiny benchmarks.
TINY = [
    "env.num_envs=4",
    "env.n_patches=32",
    "collector.frames_per_batch=32",
    "algo.total_frames=64",
    "algo.epochs=1",
    "algo.minibatch_size=16",
    "model.channels=8",
    "model.hidden=32",
    "eval.n=2",
    "eval.max_steps=3",
    "eval.report_steps=[1,3]",
    "eval.every=0",
    "eval.at_start=false",
    "logger=none",
    "logger.progress_bar=false",
    "threads=1",
]

needs_ray = needs("ray", "ray")
needs_joblib = needs("hydra_plugins.hydra_joblib_launcher", "launchers")

register_configs()


def make_cfg(out_dir: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=[f"out_dir={out_dir}", *TINY, *overrides])


def test_collector_options_compose_and_sync_is_an_alias(tmp_path):
    assert make_cfg(tmp_path).collector.name == "single"  # the default
    assert make_cfg(tmp_path, "collector=sync").collector.name == "single"
    cfg = make_cfg(tmp_path, "collector=ray")
    assert (cfg.collector.name, cfg.collector.num_workers, cfg.collector.address) == ("ray", 2, None)
    assert make_cfg(tmp_path, "collector=multiprocess").collector.num_workers == 2


def test_unknown_collector_and_bad_split_fail_clearly(tmp_path):
    cfg = make_cfg(tmp_path, "collector.name=mpi")
    env = build_env(cfg)
    actor, _ = build_models(cfg)
    with pytest.raises(ValueError, match="unknown collector.name 'mpi'"):
        build_collector(cfg, env, actor)
    cfg = make_cfg(tmp_path, "collector=multiprocess", "collector.num_workers=3")
    with pytest.raises(ValueError, match=r"multiple of collector.num_workers x env.num_envs \(3 x 4 = 12\)"):
        build_collector(cfg, env, actor)


def test_worker_envs_are_picklable_and_differently_seeded(tmp_path):
    import pickle

    cfg = make_cfg(tmp_path)
    maker = EnvMaker({**cfg.env}, worker_seed(0, 1), "cpu")
    env = pickle.loads(pickle.dumps(maker))()
    assert env.batch_size == torch.Size([4])
    seeds = {worker_seed(s, w) for s in range(3) for w in range(3)}
    assert len(seeds) == 9  # seed 0 worker 1 is not seed 1 worker 0


def test_cuda_request_without_gpu_fails_clearly(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present: bench/cuda_check.py covers the CUDA path")
    with pytest.raises(
        ValueError, match=r"device='cuda' was asked for but torch.cuda.is_available\(\) is False"
    ):
        check_device("cuda")
    with pytest.raises(ValueError, match="torch.cuda.is_available"):
        run(make_cfg(tmp_path, "device=cuda"))
    assert check_device("cpu") == torch.device("cpu")


def _loc_error(collector, actor, batches: int) -> list[float]:
    """Max |loc| difference between what the workers' policy wrote and the trainer's actor, per batch,
    perturbing the trainer's weights after each batch (as a PPO update does)."""
    errors = []
    for i, data in enumerate(collector):
        with torch.no_grad():
            ref = actor(data.select("observation").clone())["loc"]
        errors.append(float((ref - data["loc"]).abs().max()))
        if i + 1 == batches:
            break
        with torch.no_grad():
            for p in actor.parameters():
                p.add_(0.1 * torch.randn_like(p))
    return errors


@pytest.mark.slow
def test_multiprocess_collector_two_workers_trains_and_syncs_weights(tmp_path):
    cfg = make_cfg(tmp_path, "collector=multiprocess", "collector.num_workers=2")
    env = build_env(cfg)
    actor, _ = build_models(cfg)
    collector = build_collector(cfg, env, actor)
    try:
        errors = _loc_error(collector, actor, 3)
    finally:
        collector.shutdown()
    assert max(errors) < 1e-4, errors  # every batch came from the latest weights
    metrics = run(cfg)
    assert metrics["frames"] == 64 and metrics["iteration"] == 2
    assert (tmp_path / "checkpoints" / "last.pt").is_file()
    # resumed with a larger budget, it ends exactly on the new budget
    resumed = run(make_cfg(tmp_path, "collector=multiprocess", "algo.total_frames=96", f"resume={tmp_path}"))
    assert resumed["frames"] == 96 and resumed["iteration"] == 3


@pytest.mark.slow
@needs_ray
def test_ray_collector_local_instance_two_cpus(tmp_path):
    import ray

    cfg = make_cfg(tmp_path, "collector=ray", "collector.num_cpus=2", "collector.num_workers=2")
    env = build_env(cfg)
    actor, _ = build_models(cfg)
    collector = build_collector(cfg, env, actor)
    try:
        assert ray.is_initialized() and ray.cluster_resources().get("CPU") == 2.0
        errors = _loc_error(collector, actor, 2)
    finally:
        collector.shutdown()
    assert max(errors) < 1e-4, errors
    assert not ray.is_initialized()  # the local instance the collector started is gone
    metrics = run(cfg)
    assert metrics["frames"] == 64 and metrics["iteration"] == 2
    assert not ray.is_initialized()


@pytest.mark.slow
@needs_joblib
def test_joblib_sweep_runs_each_seed(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "train.py",
        "-m",
        "hydra/launcher=local",
        "seed=0,1",
        f"hydra.sweep.dir={sweep}",
        # conf's default subdir (every override) is longer than a file name may be with TINY
        "hydra.sweep.subdir=${hydra.job.num}_seed${seed}",
        *TINY,
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    runs = sorted(p.parent.parent.name for p in sweep.glob("*/checkpoints/last.pt"))
    assert runs == ["0_seed0", "1_seed1"], runs
    assert "Joblib.Parallel" in done.stderr + done.stdout  # the launcher, not the basic one
