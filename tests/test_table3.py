"""``paint-rl table3`` on tiny synthetic images: table rows, JSON, baselines' order, bad input."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import torch
from PIL import Image

from paint_rl.cli import main
from paint_rl.envs.data import ImageSource
from paint_rl.eval.table3 import PAPER_TABLE3, cut_patches, label
from tests.conftest import synthetic_images

FAST = ["--n", "2", "--size", "64", "--strokes", "30", "--threads", "1", "--no-progress"]


@pytest.fixture
def image_dir(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    for i, image in enumerate(synthetic_images(3, size=96, seed=1)):
        Image.fromarray(image).save(folder / f"img{i}.png")
    return folder


def test_table3_greedy_and_random(tmp_path, image_dir):
    out = tmp_path / "t3.md"
    code = main(
        [
            "table3",
            "--images",
            str(image_dir),
            *FAST,
            "--agents",
            "greedy,random",
            "--out",
            str(out),
            "--pictures",
            str(tmp_path / "pics"),
        ]
    )
    assert code == 0
    table = out.read_text()
    assert "| greedy search |" in table and "| random policy |" in table
    # up to 2000 strokes the greedy search's paintings are polished by default, the random ones not
    assert "| greedy search + polish (60 steps) | " in table and "| random policy | " in table
    assert "| paper: LPaintB | 1485 (scale not stated) | 98.25 |" in table
    assert "| paper: PaintBot | 1920 (scale not stated) | 97.74 |" in table
    assert "| policy" not in table
    data = json.loads(out.with_suffix(".json").read_text())
    assert data["n"] == 2 and data["size"] == 64 and data["strokes"] == 30
    assert data["paper"] == PAPER_TABLE3
    for agent in ("greedy", "random"):
        rows = data["patches"][agent]
        assert [r["patch"] for r in rows] == [0, 1]
        assert all(r["strokes"] <= 30 for r in rows)
        assert all(r["polish"] == (60 if agent == "greedy" else 0) for r in rows)
        for key in ("l2_255", "cumulative_reward", "psnr", "ssim", "seconds"):
            values = [r[key] for r in rows]
            assert data["summary"][agent][key]["mean"] == pytest.approx(np.mean(values))
        assert all(r["l2_255"] == pytest.approx(r["l2"] * 255**2) for r in rows)
    assert list(data["by_image"]) == ["img0", "img1"]
    for image, means in data["by_image"].items():
        (row,) = [r for r in data["patches"]["greedy"] if r["image"] == image]
        assert means["greedy"] == pytest.approx(row["cumulative_reward"])
        assert f"| {image} | {means['greedy']:.2f} | {means['random']:.2f} |" in table
    greedy = data["summary"]["greedy"]["cumulative_reward"]["mean"]
    random = data["summary"]["random"]["cumulative_reward"]["mean"]
    assert greedy > random
    assert data["summary"]["greedy"]["l2_255"]["mean"] < data["summary"]["random"]["l2_255"]["mean"]
    grid = Image.open(tmp_path / "pics" / "grid.png")
    assert grid.size[0] > 3 * 200 > grid.size[1]  # target, greedy, random side by side; 2 rows
    assert data["grid"] == ["img0", "img1"]  # the first patch of each image


def test_table3_bundled_policy(tmp_path, image_dir):
    out = tmp_path / "t3.md"
    code = main(
        ["table3", "--images", str(image_dir), *FAST, "--n", "1", "--agents", "policy", "--out", str(out)]
    )
    assert code == 0
    data = json.loads(out.with_suffix(".json").read_text())
    assert data["checkpoint"] == "bundled" and list(data["patches"]) == ["policy"]
    assert "| policy (this repo) |" in out.read_text()
    assert data["config"]["start"] == "error"  # the painter's default brush start
    args = [
        "table3",
        "--images",
        str(image_dir),
        *FAST,
        "--n",
        "1",
        "--agents",
        "random",
        "--start",
        "uniform",
    ]
    assert main([*args, "--out", str(out)]) == 0
    assert json.loads(out.with_suffix(".json").read_text())["config"]["start"] == "uniform"


def test_table3_folder_without_images(tmp_path, caplog):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no pictures here")
    code = main(
        ["table3", "--images", str(empty), *FAST, "--agents", "random", "--out", str(tmp_path / "t.md")]
    )
    assert code == 2
    assert "no images" in caplog.text and str(empty) in caplog.text
    assert not (tmp_path / "t.md").exists()


def test_row_labels_name_the_polish_steps():
    assert label("greedy") == "greedy search"
    assert label("greedy", (60, 60)) == "greedy search + polish (60 steps)"
    assert label("greedy", (57, 60)) == "greedy search + polish (57 to 60 steps)"
    assert label("random", (0, 0)) == "random policy"


def test_cut_patches_upscale_or_skip(caplog):
    caplog.set_level(logging.INFO, logger="paint_rl.eval.table3")
    small = np.zeros((50, 80, 3), np.uint8)
    small[:, 40:] = 200
    big = synthetic_images(1, size=96, seed=2)[0]
    source = ImageSource(("small", "big"), (lambda: small, lambda: big))
    patches = list(cut_patches(source, 4, 64, seed=0))
    assert [name for _, name, _ in patches] == ["small", "small", "big", "big"]
    assert all(p.shape == (3, 64, 64) for _, _, p in patches)
    assert "upscaled to 103 x 64" in caplog.text
    again = list(cut_patches(source, 4, 64, seed=0))
    assert all((a[2] == b[2]).all() for a, b in zip(patches, again, strict=True))
    skipped = list(cut_patches(source, 4, 64, seed=0, small="skip"))
    assert [name for _, name, _ in skipped] == ["big"] * 4
    assert "small: 80 x 50 is smaller than the 64 px patch; skipped" in caplog.text
    only_small = ImageSource(("small",), (lambda: small,))
    with pytest.raises(ValueError, match="no image is at least 64 x 64"):
        list(cut_patches(only_small, 2, 64, seed=0, small="skip"))


def test_grid_sheet_lays_out_labelled_columns_and_keeps_each_rows_aspect():
    from paint_rl.render.images import grid_sheet

    red, blue = torch.zeros(3, 20, 40), torch.zeros(3, 30, 30)
    red[0], blue[2] = 1.0, 1.0
    sheet = grid_sheet([[red, red], [blue, blue]], ["a", "b"], tile=40, head=10, pad=2)
    assert sheet.size == (2 * 42 + 2, 10 + 20 + 40 + 3 * 2)  # rows 20 (2:1) and 40 (1:1) px high
    assert sheet.getpixel((2 + 42 + 20, 10 + 2 + 10)) == (255, 0, 0)  # second column, first row
    assert sheet.getpixel((2 + 20, 10 + 2 + 20 + 2 + 20)) == (0, 0, 255)  # first column, second row
    assert sheet.getpixel((1, 30)) == (255, 255, 255)  # the padding


def test_table3_budget_split_options_reach_the_config_and_bad_values_exit_2(tmp_path, image_dir):
    out = tmp_path / "t3.md"
    args = ["table3", "--images", str(image_dir), *FAST, "--n", "1", "--agents", "random", "--out", str(out)]
    assert main(args) == 0
    assert json.loads(out.with_suffix(".json").read_text())["config"]["coarse_floor"] is True
    assert main([*args, "--no-coarse-floor", "--scale-power", "1"]) == 0
    config = json.loads(out.with_suffix(".json").read_text())["config"]
    assert config["coarse_floor"] is False and config["scale_power"] == 1.0
    out.unlink()
    for bad in ("-1", "nan", "inf"):
        assert main([*args, "--scale-power", bad]) == 2
        assert not out.exists()


def test_table3_ctrl_c_writes_the_patches_every_agent_finished(tmp_path, image_dir, monkeypatch):
    from paint_rl.cli import table3 as command

    paint = command.Painter.paint
    calls = {"n": 0}

    def paint_then_ctrl_c(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 4:  # patch 0 by both agents, patch 1 by the first: then Ctrl-C
            raise KeyboardInterrupt
        return paint(self, *args, **kwargs)

    monkeypatch.setattr(command.Painter, "paint", paint_then_ctrl_c)
    out = tmp_path / "t3.md"
    argv = ["table3", "--images", str(image_dir), *FAST, "--n", "3", "--agents", "random,greedy-window"]
    assert main([*argv, "--out", str(out)]) == 130
    data = json.loads(out.with_suffix(".json").read_text())
    assert data["interrupted"] is True and data["n"] == 1
    assert [len(r) for r in data["patches"].values()] == [1, 1]
    table = out.read_text()
    assert "1 patches of 64 x 64" in table and "| random policy |" in table
