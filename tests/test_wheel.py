"""The package as a user installs it: a wheel in a fresh venv, used from a folder outside the repo."""

from __future__ import annotations

import os
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.test_train import TINY

ROOT = Path(__file__).resolve().parents[1]


def _run(*cmd, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    out = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, (
        f"{cmd} failed ({out.returncode}):\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    )
    return out


@pytest.mark.slow
def test_wheel_trains_and_paints_outside_the_repo(tmp_path):
    # The wheel, built from this checkout without network (setuptools is in the dev venv).
    dist = tmp_path / "dist"
    _run(
        sys.executable,
        "-m",
        "pip",
        "wheel",
        "--no-deps",
        "--no-build-isolation",
        "-q",
        "-w",
        dist,
        ROOT,
        cwd=tmp_path,
    )
    (wheel,) = dist.glob("paint_rl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "paint_rl/conf/config.yaml" in names and "paint_rl/conf/algo/ppo_ssl.yaml" in names
    assert "paint_rl/assets/policy.pt" in names and "paint_rl/assets/sample.jpg" in names
    assert "paint_rl/assets/policy_deterministic.pt" in names

    # A fresh venv holding only the wheel; the dependencies come from this venv through a .pth
    # (site-packages of a .pth line are not scanned for .pth files, so this checkout's editable
    # install stays out of it).
    venv = tmp_path / "venv"
    _run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path)
    python = venv / "bin" / "python"
    purelib = Path(
        subprocess.check_output(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True
        ).strip()
    )
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()] or [sysconfig.get_paths()["purelib"]]
    (purelib / "_paint_rl_test_deps.pth").write_text("\n".join(deps) + "\n")
    _run(sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "-q", wheel, cwd=tmp_path)

    work = tmp_path / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    where = _run(python, "-c", "import paint_rl; print(paint_rl.__file__)", cwd=work, env=env).stdout
    assert Path(where.strip()).is_relative_to(venv), where
    cli = venv / "bin" / "paint-rl"

    job = _run(cli, "train", "algo=ppo_ssl", "--cfg", "job", cwd=work, env=env).stdout
    assert "name: ppo_ssl" in job and "canvas_size: 41" in job

    # A tiny real run: it lands in outputs/ of the working directory, with its checkpoint.
    tiny = [o for o in TINY if not o.startswith("checkpoint_every")] + [
        "logger=none",
        "threads=1",
        "eval.every=0",
    ]
    _run(cli, "train", "algo=ppo", *tiny, cwd=work, env=env)
    assert list((work / "outputs" / "ppo").glob("*/checkpoints/last.pt"))

    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)).save(work / "small.png")
    _run(cli, "paint", "small.png", "--strokes", "30", "--out", "painted", "--no-gif", cwd=work, env=env)
    assert (work / "painted" / "painting.png").is_file() and (work / "painted" / "metrics.json").is_file()
    # the shipped deterministic policy by its name, from the installed package
    _run(
        cli,
        "paint",
        "small.png",
        "--checkpoint",
        "deterministic",
        "--proposals",
        "1",
        "--strokes",
        "30",
        "--out",
        "painted_det",
        "--no-gif",
        cwd=work,
        env=env,
    )
    assert (work / "painted_det" / "painting.png").is_file()
