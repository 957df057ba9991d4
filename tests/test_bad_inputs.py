"""A battery of bad inputs, made here, driven through the CLI (issue 14): each gets its documented
answer (docs/painting.md, docs/training.md): exit 0 with a painting, or exit 2 with one line naming
the file and nothing written."""

from __future__ import annotations

import json
import logging
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from paint_rl.cli import build_parser, main
from paint_rl.painter.outputs import OUTPUT_FILES
from paint_rl.render.strokes import StrokeList
from tests.conftest import synthetic_images

FAST = ["--no-progress", "--agent", "random", "--no-gif"]


def paint(*args) -> int:
    return main(["paint", *map(str, args), *FAST])


@pytest.fixture(scope="module")
def picture() -> np.ndarray:
    return synthetic_images(1, size=64, seed=4)[0]


# ---------------------------------------------------------------------- image files
def _png(img: Image.Image, path: Path, **kw) -> Path:
    img.save(path, **kw)
    return path


def _truncated(p: Path, a: np.ndarray) -> Path:
    _png(Image.fromarray(a), p, format="PNG")
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    return p


def _pickle(p: Path, a: np.ndarray) -> Path:
    p.write_bytes(pickle.dumps({"not": "an image"}))
    return p


#: name -> (maker(path, array) -> path, file name, expected exit status, text of the message)
IMAGES = {
    "truncated": (_truncated, "in.png", 2, "cannot read image"),
    "empty": (lambda p, a: (p.write_bytes(b""), p)[1], "in.png", 2, "cannot read image"),
    "text": (lambda p, a: (p.write_text("hello"), p)[1], "in.png", 2, "cannot read image"),
    "pickle": (_pickle, "in.png", 2, "cannot read image"),
    "tiny": (lambda p, a: _png(Image.fromarray(a[:20, :20]), p), "in.png", 2, "smaller than the 41 x 41"),
    "folder": (lambda p, a: (p.mkdir(), p)[1], "in.png", 2, "no images"),  # a folder without images
    "missing": (lambda p, a: p, "in.png", 2, "no such file"),
    "16-bit": (
        lambda p, a: _png(Image.fromarray((a.mean(-1) * 257).astype(np.uint16)), p),
        "in.png",
        0,
        "",
    ),
    "rgba": (lambda p, a: _png(Image.fromarray(a).convert("RGBA"), p), "in.png", 0, ""),
    "cmyk": (lambda p, a: _png(Image.fromarray(a).convert("CMYK"), p, format="JPEG"), "in.jpg", 0, ""),
    "palette": (lambda p, a: _png(Image.fromarray(a).convert("P"), p), "in.png", 0, ""),
    "webp": (lambda p, a: _png(Image.fromarray(a), p, format="WEBP"), "in.webp", 0, ""),
    "all-white": (lambda p, a: _png(Image.new("RGB", (64, 64), "white"), p), "in.png", 0, ""),
}


def _strict_json(text: str):
    def refuse(name):
        raise AssertionError(f"metrics.json holds {name}, which is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("kind", list(IMAGES))
def test_image_battery(kind, tmp_path, picture, caplog):
    make, name, status, text = IMAGES[kind]
    src = make(tmp_path / name, picture)
    out = tmp_path / "out"
    assert paint(src, "--strokes", 12, "--out", out) == status
    if status == 2:
        assert not out.exists()
        assert name in caplog.text and text in caplog.text
        assert "Traceback" not in caplog.text
    else:
        assert {p.name for p in out.iterdir()} == OUTPUT_FILES - {"timelapse.gif"}
        metrics = _strict_json((out / "metrics.json").read_text())  # all-white: PSNR inf -> null
        assert metrics["height"] == metrics["width"] == 64


def test_several_images_each_get_a_folder_and_a_bad_one_spoils_only_itself(tmp_path, caplog):
    images = synthetic_images(2, size=64, seed=5)
    a = _png(Image.fromarray(images[0]), tmp_path / "a.png")
    b = _png(Image.fromarray(images[1]), tmp_path / "b.jpg", quality=95)
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    out = tmp_path / "many"
    assert paint(a, bad, b, "--strokes", 30, "--out", out) == 2
    assert sorted(p.name for p in out.iterdir()) == ["a", "b"]
    for name in ("a", "b"):
        assert {p.name for p in (out / name).iterdir()} == OUTPUT_FILES - {"timelapse.gif"}
    assert "bad.png: cannot read image" in caplog.text and "painted 2 of 3 images; failed:" in caplog.text
    # each painting is the one its image alone gets (a fresh agent each, the same seed)
    assert paint(b, "--strokes", 30, "--out", tmp_path / "alone") == 0
    alone, batched = (StrokeList.load(p / "strokes.npz") for p in (tmp_path / "alone", out / "b"))
    for key in StrokeList._tensor_fields():  # the arrays (the NPZ's zip holds the time it was written)
        assert torch.equal(getattr(alone, key), getattr(batched, key)), key
    assert paint(b, a, "--strokes", 30, "--out", tmp_path / "again") == 0  # all good: exit 0


def test_a_folder_paints_its_images(tmp_path, caplog):
    photos = tmp_path / "photos"
    photos.mkdir()
    for i, name in enumerate(("b.PNG", "a.jpg")):
        _png(Image.fromarray(synthetic_images(1, size=64, seed=i)[0]), photos / name, quality=95)
    (photos / "notes.txt").write_text("not an image, not painted")
    (photos / "sub.png").mkdir()  # a folder, whatever its name: not painted
    out = tmp_path / "out"
    with caplog.at_level(logging.INFO, logger="paint_rl"):
        assert paint(photos, "--strokes", 20, "--out", out) == 0
    assert sorted(p.name for p in out.iterdir()) == ["a", "b"]
    assert caplog.text.index("image 1 of 2") < caplog.text.index("a.jpg") < caplog.text.index("image 2 of 2")
    # one image in a folder is still painted into --out/<name>
    (photos / "b.PNG").unlink()
    assert paint(photos, "--strokes", 20, "--out", tmp_path / "one") == 0
    assert [p.name for p in (tmp_path / "one").iterdir()] == ["a"]


def test_several_images_are_checked_before_the_first_painting(tmp_path, caplog):
    a = _png(Image.fromarray(synthetic_images(1, size=64, seed=5)[0]), tmp_path / "a.png")
    (tmp_path / "sub").mkdir()
    a2 = _png(Image.open(a), tmp_path / "sub" / "a.jpg")
    c = _png(Image.open(a), tmp_path / "c.png")
    out = tmp_path / "many"
    assert paint(a, c, a2, "--strokes", 30, "--out", out) == 2  # two would paint into many/a
    assert "both would paint into" in caplog.text and not out.exists()
    (out / "c").mkdir(parents=True)
    (out / "c" / "mine.txt").write_text("not a painting")
    assert paint(a, c, "--strokes", 30, "--out", out) == 2  # many/c is taken: nothing painted
    assert sorted(p.name for p in out.iterdir()) == ["c"] and "many/c" in caplog.text
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert paint(a, c, "--out", afile) == 2 and "is a file" in caplog.text


def test_another_medium_is_made_for_the_image_read_once(tmp_path, picture, monkeypatch):
    import paint_rl.envs.data as data
    import paint_rl.painter.painter as painter

    reads, read = [], data.load_image

    def counted(path, *args, **kwargs):
        reads.append(path)
        return read(path, *args, **kwargs)

    monkeypatch.setattr(painter, "load_image", counted)
    monkeypatch.setattr(data, "load_image", counted)  # wherever the command would read it
    src = _png(Image.fromarray(picture[:48]), tmp_path / "in.png")
    out = tmp_path / "out"
    assert paint(src, "--strokes", 12, "--medium", "soft", "--out", out) == 0
    assert len(reads) == 1
    metrics = _strict_json((out / "metrics.json").read_text())
    assert (metrics["height"], metrics["width"]) == (48, 64) and metrics["strokes"] == 12


def test_a_sideways_phone_photo_is_painted_upright(tmp_path, picture):
    """Stored 64 wide and 48 high with EXIF orientation 6: shown, and painted, 48 wide and 64 high."""
    img = Image.fromarray(picture[:48])
    exif = img.getexif()
    exif[0x0112] = 6
    src = tmp_path / "phone.jpg"
    img.save(src, exif=exif, quality=95)
    out = tmp_path / "out"
    assert paint(src, "--strokes", 12, "--out", out) == 0
    metrics = _strict_json((out / "metrics.json").read_text())
    assert (metrics["height"], metrics["width"]) == (64, 48)
    with Image.open(out / "painting.png") as painted:
        assert painted.size == (48, 64)


def test_decompression_bomb_is_refused_and_pillows_limit_does_not_override(
    tmp_path, picture, caplog, monkeypatch
):
    src = _png(Image.fromarray(picture), tmp_path / "in.png")
    assert paint(src, "--strokes", 5, "--out", tmp_path / "a", "--max-pixels", 1000) == 2
    assert "exceeds the limit" in caplog.text and not (tmp_path / "a").exists()
    # Pillow's own limit (here lowered below the image) must not override a larger --max-pixels
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)
    assert paint(src, "--strokes", 5, "--out", tmp_path / "b", "--max-pixels", 10**6) == 0
    assert Image.MAX_IMAGE_PIXELS == 1000  # and it is left as it was


def test_zero_strokes_report_zero_reward(tmp_path, picture):
    src = _png(Image.fromarray(picture), tmp_path / "in.png")
    assert paint(src, "--strokes", 0, "--out", tmp_path / "out") == 0
    metrics = _strict_json((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["strokes"] == 0 and metrics["cumulative_reward"] == 0.0


# ---------------------------------------------------------------------- output folders
@pytest.fixture
def src(tmp_path, picture) -> Path:
    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "other.txt").write_text("keep me")
    return _png(Image.fromarray(picture), folder / "myphoto.png")


def test_out_holding_the_input_is_refused_even_with_force(src, caplog):
    for out in (src.parent, src.parent.parent):
        for flags in (["--overwrite"], ["--overwrite", "--force"]):
            assert paint(src, "--strokes", 5, "--out", out, *flags) == 2
    assert "holds the input" in caplog.text
    assert sorted(p.name for p in src.parent.iterdir()) == ["myphoto.png", "other.txt"]


def test_out_holding_the_current_folder_is_refused(src, tmp_path, monkeypatch, caplog):
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    assert paint(src, "--strokes", 5, "--out", ".", "--overwrite", "--force") == 2
    assert "current folder" in caplog.text and (work / "notes.txt").read_text() == "mine"


def test_overwrite_replaces_only_a_painter_folder_unless_forced(src, tmp_path, caplog):
    foreign = tmp_path / "results"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    assert paint(src, "--strokes", 5, "--out", foreign, "--overwrite") == 2
    assert "not a folder the painter made" in caplog.text
    assert (foreign / "thesis.tex").read_text() == "precious"
    assert paint(src, "--strokes", 5, "--out", foreign, "--force") == 2  # --force needs --overwrite
    assert paint(src, "--strokes", 5, "--out", foreign, "--overwrite", "--force") == 0
    assert (foreign / "metrics.json").is_file() and not (foreign / "thesis.tex").exists()
    # a painter's folder is replaced with --overwrite alone
    assert paint(src, "--strokes", 6, "--out", foreign, "--overwrite") == 0
    assert json.loads((foreign / "metrics.json").read_text())["strokes"] == 6


def test_overwrite_onto_a_file_leaves_no_old_copy(src, tmp_path):
    target = tmp_path / "result"
    target.write_text("a file")
    assert paint(src, "--strokes", 5, "--out", target, "--overwrite") == 2  # not a painter's folder
    assert paint(src, "--strokes", 5, "--out", target, "--overwrite", "--force") == 0
    assert target.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["photos", "result"]  # no .result.old<pid>


def test_folder_that_appears_while_painting_is_kept(src, tmp_path, monkeypatch, caplog):
    """Another painter (or the user) makes --out while this one paints: nothing of either is lost."""
    from paint_rl.painter import painter as painter_mod

    out = tmp_path / "X"
    original = painter_mod.Painter.paint

    def paint_then_someone_writes(self, *args, **kwargs):
        result = original(self, *args, **kwargs)
        out.mkdir()
        (out / "precious.txt").write_text("hi")
        return result

    monkeypatch.setattr(painter_mod.Painter, "paint", paint_then_someone_writes)
    assert paint(src, "--strokes", 5, "--out", out) == 2
    assert (out / "precious.txt").read_text() == "hi" and sorted(p.name for p in out.iterdir()) == [
        "precious.txt"
    ]
    kept = tmp_path / "X-2"
    assert json.loads((kept / "metrics.json").read_text())["strokes"] == 5
    assert "appeared" in caplog.text and str(kept) in caplog.text
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folders left


def test_overwrite_keeps_a_folder_that_gained_a_file_while_painting(src, tmp_path, monkeypatch, caplog):
    """--overwrite replaces the folder as it was when painting began, not a file written into it
    meanwhile: the new painting then goes beside it."""
    from paint_rl.painter import painter as painter_mod

    out = tmp_path / "X"
    assert paint(src, "--strokes", 4, "--out", out) == 0
    original = painter_mod.Painter.paint

    def paint_then_someone_writes(self, *args, **kwargs):
        result = original(self, *args, **kwargs)
        (out / "notes.txt").write_text("mine")
        return result

    monkeypatch.setattr(painter_mod.Painter, "paint", paint_then_someone_writes)
    assert paint(src, "--strokes", 6, "--out", out, "--overwrite") == 2
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "metrics.json").read_text())["strokes"] == 4  # the old painting, untouched
    assert json.loads((tmp_path / "X-2" / "metrics.json").read_text())["strokes"] == 6
    assert "changed while painting" in caplog.text


def test_unwritable_place_fails_before_painting(src, tmp_path, monkeypatch, caplog):
    from paint_rl.painter import painter as painter_mod

    def never(*args, **kwargs):
        raise AssertionError("painted although the output cannot be written")

    monkeypatch.setattr(painter_mod.Painter, "paint", never)
    blocker = tmp_path / "afile"
    blocker.write_text("")
    assert paint(src, "--strokes", 5, "--out", blocker / "out") == 2
    assert str(blocker) in caplog.text and "cannot write" in caplog.text


def test_write_error_names_the_output_folder(src, tmp_path, monkeypatch, caplog):
    import paint_rl.painter.painter as painter_mod

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(painter_mod, "write_svg", full)
    out = tmp_path / "out"
    assert paint(src, "--strokes", 5, "--out", out) == 2
    assert f"{out}: writing the outputs failed (No space left on device)" in caplog.text
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_painters_side_by_side_default_to_one_thread():
    """The default thread count is chosen at run time: 1 as soon as another process is runnable."""
    from paint_rl.cli.paint import default_threads

    args = build_parser("paint").parse_args(["paint", "x.png"])
    assert args.threads is None
    assert default_threads("0.10 0.20 0.30 2/300 4242", cores=2) == 1


def test_painting_stops_on_a_flat_loss():
    """A budget far beyond what the image needs stops once the loss is flat (item 8)."""
    from paint_rl.painter.agents import RandomAgent
    from paint_rl.painter.painter import Painter, PainterConfig

    noise = torch.rand(3, 48, 48, generator=torch.Generator().manual_seed(0))
    painter = Painter(RandomAgent(seed=0), PainterConfig(plateau_strokes=60, scales=(1,)), seed=0)
    result = painter.paint(noise, 10**7)
    assert len(result.strokes) < 5000 and painter.plateaus == 1


# ---------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def good_checkpoint(tmp_path_factory) -> Path:
    """An untrained policy of the default config, saved as the trainer saves one (no training)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from paint_rl.train import checkpoint as ckpt
    from paint_rl.train.builders import build_models, model_signature
    from paint_rl.train.config import CONFIG_DIR, register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["out_dir=.", "model.channels=8", "model.hidden=16"])
    actor, critic = build_models(cfg)
    payload = {
        "actor": actor.state_dict(),
        "critic": critic.state_dict(),
        "config": OmegaConf.to_yaml(cfg, resolve=True),
        "signature": model_signature(cfg),
        "frames": 0,
    }
    return ckpt.save_checkpoint(tmp_path_factory.mktemp("ckpt") / "good.pt", payload)


def _variant(good: Path, path: Path, change) -> Path:
    from paint_rl.train.checkpoint import save_checkpoint

    data = torch.load(good, weights_only=True)
    data.pop("format")
    change(data)
    return save_checkpoint(path, data)


def _nan(part: str):
    def change(data):
        key = next(k for k in data[part] if k.endswith("weight"))
        data[part][key] = torch.full_like(data[part][key], float("nan"))

    return change


def _huge_obs(data):
    data["config"] = data["config"].replace("obs_size: 41", "obs_size: 4000")
    data["signature"]["obs_shape"] = [12, 4000, 4000]


def _inf_output(data):
    key = next(k for k in data["critic"] if k.endswith("1.bias"))  # the critic's head
    data["critic"][key] = torch.full_like(data["critic"][key], 3e38)
    w = next(k for k in data["critic"] if k.endswith("1.weight"))
    data["critic"][w] = torch.full_like(data["critic"][w], 3e38)


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def _malicious(good: Path, path: Path) -> Path:
    torch.save({"format": "paint_rl.checkpoint/1", "x": _Evil()}, path)
    return path


#: name -> (maker(good, path) -> path, a piece of the message)
CHECKPOINTS = {
    "no-actor": (lambda g, p: _variant(g, p, lambda d: d.pop("actor")), "no actor weights"),
    "no-config": (lambda g, p: _variant(g, p, lambda d: d.pop("config")), "no run config"),
    "bad-yaml": (
        lambda g, p: _variant(g, p, lambda d: d.update(config="env: !!python/object:os.system {}")),
        "not valid YAML",
    ),
    "nan-actor": (lambda g, p: _variant(g, p, _nan("actor")), "NaN or infinite weights"),
    "nan-critic": (lambda g, p: _variant(g, p, _nan("critic")), "NaN or infinite weights"),
    "inf-outputs": (lambda g, p: _variant(g, p, _inf_output), "NaN or infinite"),
    "wrong-shapes": (
        lambda g, p: _variant(g, p, lambda d: d.update(actor={k: v[..., :1] for k, v in d["actor"].items()})),
        "has shape",
    ),
    "huge-obs-size": (lambda g, p: _variant(g, p, _huge_obs), "has shape"),
    "other-signature": (
        lambda g, p: _variant(g, p, lambda d: d["signature"]["model"].update(hidden=99)),
        "incompatible checkpoint",
    ),
    "malicious-pickle": (_malicious, "could run code"),
    "not-ours": (
        lambda g, p: (torch.save({"weights": torch.zeros(2)}, p), p)[1],
        "not a paint_rl checkpoint",
    ),
    "junk": (lambda g, p: (p.write_bytes(b"junk"), p)[1], "not a loadable"),
    "empty": (lambda g, p: (p.write_bytes(b""), p)[1], "not a loadable"),
}


@pytest.mark.parametrize("kind", list(CHECKPOINTS))
def test_checkpoint_battery(kind, good_checkpoint, tmp_path, picture, caplog, monkeypatch):
    """paint, evaluate and export-policy share one loader: each refuses the file with exit 2."""
    from paint_rl.train import builders

    make, text = CHECKPOINTS[kind]
    bad = make(good_checkpoint, tmp_path / f"{kind}.pt")
    if kind == "huge-obs-size":  # refused before any network of that size is built
        monkeypatch.setattr(builders, "build_models", lambda cfg: pytest.fail("built the networks"))
    src = _png(Image.fromarray(picture), tmp_path / "in.png")
    runs = {
        "paint": [
            "paint",
            str(src),
            "--agent",
            "policy",
            "--checkpoint",
            str(bad),
            "--strokes",
            "5",
            "--out",
            str(tmp_path / "o"),
        ],
        "evaluate": ["evaluate", str(bad), "--out", str(tmp_path / "e.json"), "--n", "2"],
        "export-policy": ["export-policy", str(bad), "--out", str(tmp_path / "x.pt")],
    }
    for command, argv in runs.items():
        caplog.clear()
        assert main(argv) == 2, command
        assert bad.name in caplog.text and text in caplog.text, (command, caplog.text)
        assert "weights_only=False" not in caplog.text
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([bad.name, "in.png"])


def test_good_checkpoint_exports_and_the_bundled_policy_needs_asking(good_checkpoint, tmp_path, monkeypatch):
    from paint_rl.train import checkpoint as ckpt

    with pytest.raises(SystemExit):  # no --out: refused by the parser, the package is not written
        main(["export-policy", str(good_checkpoint)])
    assert main(["export-policy", str(good_checkpoint), "--out", str(tmp_path / "p.pt")]) == 0
    actor, _, _ = ckpt.load_policy(tmp_path / "p.pt")
    bundled = tmp_path / "assets" / "policy.pt"
    monkeypatch.setattr("paint_rl.cli.export_policy.BUNDLED_POLICY", bundled)
    assert main(["export-policy", str(good_checkpoint), "--bundled"]) == 0
    assert bundled.is_file()


# ---------------------------------------------------------------------- the envs' boundaries
def test_torchrl_env_checks_targets_and_actions(bank):
    from tensordict import TensorDict

    from paint_rl.envs.painting_env import PaintingEnv

    env = PaintingEnv(2, canvas_size=41, references=bank, seed=0)
    target = torch.rand(2, 3, 41, 41)
    for bad, text in (
        ((target * 255).to(torch.uint8), "floating-point image"),
        (target * 255, r"expected \[0, 1\]"),
        (target[:, :2], "must have shape"),
    ):
        with pytest.raises(ValueError, match=text):
            env.reset(TensorDict(target=bad, batch_size=[2]), set_state=True)
    td = env.reset(TensorDict(target=target.double(), batch_size=[2]), set_state=True)  # float64: converted
    for action, text in (
        (torch.rand(2, 7), r"shape \(2, 6\)"),
        (torch.rand(2, 5), r"shape \(2, 6\)"),
        (torch.ones(2, 6, dtype=torch.int64), "floating-point"),
        (torch.full((2, 6), float("nan")), "NaN"),
    ):
        with pytest.raises(ValueError, match=text):
            env.step(td.clone().set("action", action))
    action = torch.rand(2, 6, generator=torch.Generator().manual_seed(1))
    a = env.step(td.clone().set("action", action))
    b = env.step(td.clone().set("action", action.double()))  # float64: converted, same stroke
    assert torch.equal(a["next", "canvas"], b["next", "canvas"])


def test_gym_env_checks_targets_and_actions(bank):
    from paint_rl.envs.gym_env import PaintGymEnv

    env = PaintGymEnv(canvas_size=41, references=bank)
    target = np.random.default_rng(0).random((3, 41, 41))
    with pytest.raises(ValueError, match="floating-point image"):
        env.reset(options={"target": (target * 255).astype(np.uint8)})
    with pytest.raises(ValueError, match=r"expected \[0, 1\]"):
        env.reset(options={"target": target * 255})
    env.reset(options={"target": target})  # float64: converted
    with pytest.raises(ValueError, match="6 values"):
        env.step(np.zeros(7, np.float32))
    with pytest.raises(ValueError, match="floating-point"):
        env.step(np.zeros(6, np.int64))
    env.step(np.full(6, 0.5))  # float64: converted


def test_checkpoint_temporaries_of_a_killed_write_are_removed(tmp_path):
    from paint_rl.train import checkpoint as ckpt

    path = tmp_path / "checkpoints" / "last.pt"
    ckpt.save_checkpoint(path, {"frames": 1})
    stale = path.with_name("last.pt.abc123.tmp")  # what a kill -9 during torch.save leaves
    stale.write_bytes(b"half")
    os.utime(stale, (1, 1))
    fresh = path.with_name("last.pt.def456.tmp")  # another writer's, still being written
    fresh.write_bytes(b"half")
    ckpt.save_checkpoint(path, {"frames": 2})
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt", fresh.name]


def test_ctrl_c_is_one_line_and_exit_130(tmp_path, picture, monkeypatch, caplog):
    from paint_rl.painter import painter as painter_mod

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(painter_mod.Painter, "paint", interrupted)
    src = _png(Image.fromarray(picture), tmp_path / "in.png")
    assert paint(src, "--strokes", 5, "--out", tmp_path / "out") == 130
    assert "interrupted" in caplog.text and not (tmp_path / "out").exists()


def test_ctrl_c_in_training_is_exit_130(tmp_path, monkeypatch):
    from paint_rl.train import run as run_mod

    def interrupted(cfg):
        raise KeyboardInterrupt

    monkeypatch.setattr(run_mod, "run", interrupted)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:  # Hydra's app ends the process with the status
        main(["train", "hydra.run.dir=outputs/x", "logger.progress_bar=false"])
    assert info.value.code == 130


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "ckpt.pt", "--out", "e.json", "--n", "0"],
        ["evaluate", "ckpt.pt", "--out", "e.json", "--max-steps", "0"],
        ["evaluate", "ckpt.pt", "--out", "e.json", "--t-min", "-1"],
        ["evaluate", "ckpt.pt", "--out", "e.json", "--seed", "-1"],
        ["evaluate", "ckpt.pt", "--out", "e.json", "--threads", "-1"],
        ["table2", "runs", "--n", "0"],
        ["table2", "runs", "--greedy-k", "-3"],
        ["demo", "--episodes", "0"],
        ["demo", "--strokes", "x"],
        ["table3", "--n", "0"],
        ["table3", "--size", "-5"],
        ["table3", "--strokes", "-1"],
        ["table3", "--max-images", "0"],
        ["table3", "--proposals", "0"],
        ["table3", "--tile", "0"],
    ],
)
def test_report_commands_refuse_bad_counts(argv, capsys):
    """Counts out of range are usage errors (exit 2) naming the option, before anything loads."""
    from paint_rl.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert f"argument {argv[-2]}" in capsys.readouterr().err


@pytest.fixture
def blocked(tmp_path) -> dict[str, Path]:
    """Report paths that cannot be written: a folder in place of the file, a file in place of a
    parent folder."""
    (tmp_path / "a_folder").mkdir()
    (tmp_path / "a_file").write_text("")
    return {"folder": tmp_path / "a_folder", "under a file": tmp_path / "a_file" / "sub" / "r.json"}


@pytest.mark.parametrize("where", ["folder", "under a file"])
@pytest.mark.parametrize(
    "command",
    ["evaluate", "table3", "table3 --json", "table3 --pictures", "table2", "export-policy", "demo"],
)
def test_report_commands_refuse_an_unwritable_report_before_the_work(
    command, where, blocked, tmp_path, monkeypatch, caplog
):
    """An hour of evaluation or painting is not lost to a report that cannot be written at the end:
    the path is checked first (exit 2, the option and path named), and nothing is made."""
    import paint_rl.cli.demo as demo_cli
    import paint_rl.cli.export_policy as export_cli
    import paint_rl.cli.table3 as table3_cli
    import paint_rl.train.checkpoint as checkpoint

    def never(*args, **kwargs):
        raise AssertionError("the work started although the report cannot be written")

    monkeypatch.setattr(checkpoint, "load_policy", never)  # evaluate, table2
    monkeypatch.setattr(table3_cli, "cut_patches", never)  # table3
    monkeypatch.setattr(table3_cli, "make_agent", never)
    monkeypatch.setattr(export_cli, "export_policy", never)
    monkeypatch.setattr(demo_cli, "paint_random", never)
    bad, good = blocked[where], tmp_path / "ok" / "report.md"
    option = command.split()[-1] if " " in command else "--out"
    # --pictures and demo's --out name a folder: the bad one is then a file in its place, or under a file
    takes_folder = command in ("table3 --pictures", "demo")
    if takes_folder and where == "folder":
        bad = bad.parent / "a_file"
    argv = {
        "evaluate": ["evaluate", "bundled", "--out", bad],
        "table3": ["table3", "--out", bad],
        "table3 --json": ["table3", "--out", good, "--json", bad],
        "table3 --pictures": ["table3", "--out", good, "--pictures", bad],
        "table2": ["table2", tmp_path, "--out", bad],
        "export-policy": ["export-policy", "bundled", "--out", bad],
        "demo": ["demo", "--out", bad],
    }[command]
    before = sorted(tmp_path.rglob("*"))
    assert main(list(map(str, argv))) == 2
    said = caplog.text
    assert str(bad) in said and ("is a f" in said or "cannot write" in said)
    assert option in said or command == "export-policy" and where == "folder"  # its own older message
    assert sorted(tmp_path.rglob("*")) == before  # no folder made for the good path either


def test_reports_are_written_whole_or_not_at_all(tmp_path, monkeypatch):
    from paint_rl.render import files

    path = files.write_text_atomic(tmp_path / "deep" / "r.md", "old")
    assert path.read_text() == "old" and path.stat().st_mode & 0o777 == 0o666 & ~files._umask()

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="No space"):
        files.write_text_atomic(path, "new, but the disk is full")
    assert path.read_text() == "old" and [p.name for p in path.parent.iterdir()] == ["r.md"]
    assert files.check_writable(tmp_path / "new" / "x.json") == tmp_path / "new" / "x.json"
    assert not (tmp_path / "new").exists()  # checked, not made
    assert files.check_writable(tmp_path / "pics" / "a", folder=True) == tmp_path / "pics" / "a"
    assert files.check_writable(tmp_path, folder=True) == tmp_path  # an existing folder
    assert not (tmp_path / "pics").exists() and not list(tmp_path.glob(".*probe"))
    with pytest.raises(OSError, match="is a file, not a folder"):
        files.check_writable(path, folder=True)


def test_ctrl_c_in_evaluate_writes_the_scores_finished(tmp_path, monkeypatch, caplog):
    """Ctrl-C during the second K: the first K's scores are written (``"interrupted": true``), exit
    130; during the first, nothing is written."""
    import paint_rl.cli.evaluate as evaluate_cli

    real = evaluate_cli.evaluate_benchmarks
    calls = []

    def interrupt_at(n):
        def scored(*args, **kwargs):
            calls.append(1)
            if len(calls) == n:
                raise KeyboardInterrupt
            return real(*args, **kwargs)

        return scored

    out = tmp_path / "e.json"
    monkeypatch.setattr(evaluate_cli, "evaluate_benchmarks", interrupt_at(2))
    argv = ["evaluate", "bundled", "--n", "2", "--max-steps", "3", "--threads", "1", "--proposals", "1,4"]
    assert main([*argv, "--out", str(out)]) == 130
    report = json.loads(out.read_text())
    assert report["interrupted"] is True and list(report["proposals"]) == ["1"]
    assert report["policy"] == report["proposals"]["1"] and "random" not in report
    assert "interrupted" in caplog.text
    calls.clear()
    monkeypatch.setattr(evaluate_cli, "evaluate_benchmarks", interrupt_at(1))
    assert main([*argv, "--out", str(tmp_path / "none.json")]) == 130
    assert not (tmp_path / "none.json").exists()
    calls.clear()
    monkeypatch.setattr(evaluate_cli, "evaluate_benchmarks", interrupt_at(0))  # never interrupts
    assert main([*argv, "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["interrupted"] is False and list(report["proposals"]) == ["1", "4"] and "random" in report


def test_training_refuses_a_run_folder_that_cannot_be_made(tmp_path, monkeypatch, caplog):
    """One line and exit 2 before Hydra starts (it would fail making the folder, exit 1)."""
    from paint_rl.cli import train as train_cli

    def never(*args, **kwargs):
        raise AssertionError("Hydra started although the run folder cannot be made")

    monkeypatch.setattr(train_cli, "train_app", never)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for override in (
        f"hydra.run.dir={blocker}",
        f"hydra.run.dir={blocker}/run",
        f"hydra.sweep.dir={blocker}",
    ):
        with pytest.raises(SystemExit) as info:
            main(["train", "algo=ppo", override])
        assert info.value.code == 2
        assert override.partition("=")[0] in caplog.text and str(blocker) in caplog.text
    # interpolated or writable folders are Hydra's to make: checked, not made
    train_cli.check_run_dirs([f"hydra.run.dir={tmp_path}/new/run", "hydra.run.dir=${now:%H}", "seed=1"])
    assert not (tmp_path / "new").exists()
