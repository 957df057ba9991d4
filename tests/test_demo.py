"""``paint-rl demo`` writes its pictures and rejects bad arguments."""

from __future__ import annotations

import pytest
from PIL import Image

from paint_rl.cli import main


def test_demo_writes_pictures(tmp_path):
    assert main(["demo", "--out", str(tmp_path), "--strokes", "3", "--episodes", "2", "--seed", "1"]) == 0
    for name in ("canvas_vs_target.png", "observation_views.png"):
        with Image.open(tmp_path / name) as img:
            assert img.format == "PNG" and img.width > 300


def test_demo_bad_arguments(tmp_path):
    with pytest.raises(SystemExit) as exc:  # a usage error: argparse names the option
        main(["demo", "--out", str(tmp_path), "--strokes", "0"])
    assert exc.value.code == 2
