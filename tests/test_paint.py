import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch
from PIL import Image
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator

from paint_rl.cli import main
from paint_rl.envs.data import ImageError
from paint_rl.painter.agents import GreedyAgent, PolicyAgent, RandomAgent
from paint_rl.painter.painter import Painter, PainterConfig, paint_image
from paint_rl.render.strokes import StrokeList
from tests.conftest import MinimalMedium, synthetic_images

OUTPUTS = {"painting.png", "strokes.npz", "painting.svg", "timelapse.gif", "metrics.json"}


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return synthetic_images(1, size=96, seed=2)[0][:, :88]  # 96 x 88, not square


@pytest.fixture
def image_file(tmp_path, image):
    path = tmp_path / "in.png"
    Image.fromarray(image).save(path)
    return path


def _tiny_policy(value: float, obs_channels: int = 12):
    """A random actor and a critic predicting the constant ``value``."""
    trunk = nn.Sequential(
        nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(obs_channels, 12), NormalParamExtractor()
    )
    actor = ProbabilisticActor(
        TensorDictModule(trunk, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": 0.0, "high": 1.0},
    )
    head = nn.Linear(obs_channels, 1)
    nn.init.zeros_(head.weight)
    nn.init.constant_(head.bias, value)
    critic = ValueOperator(
        nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), head), in_keys=["observation"]
    )
    return actor, critic


def _target(image):
    return torch.from_numpy(image).permute(2, 0, 1).float() / 255


# ---------------------------------------------------------------------- the painter
def test_greedy_painting_lowers_the_loss(image):
    painter = Painter(GreedyAgent(k=16, seed=0), seed=0)
    result = painter.paint(_target(image), 80)
    assert len(result.strokes) == 80
    assert result.loss < 0.6 * result.initial_loss
    true = float(((result.image - result.target) ** 2).mean())
    assert result.loss == pytest.approx(true, rel=1e-5)  # the error grid tracks the real loss


def test_strokes_rerendered_give_the_png(tmp_path, image):
    out = tmp_path / "out"
    metrics = paint_image(image, agent=GreedyAgent(k=8, seed=1), strokes=60, out_dir=out, seed=1)
    assert set(p.name for p in out.iterdir()) == OUTPUTS
    strokes = StrokeList.load(out / "strokes.npz")
    assert len(strokes) == metrics["strokes"] == 60
    png = torch.from_numpy(np.array(Image.open(out / "painting.png"))).permute(2, 0, 1).float()
    rerendered = strokes.render().mul(255).round()
    assert (png - rerendered).abs().max() <= 1.0
    assert strokes.scale.min() >= 1 and set(strokes.scale.tolist()) <= {1, 2}
    # the SVG holds every stroke, in order
    lines = ET.parse(out / "painting.svg").getroot().findall(".//{http://www.w3.org/2000/svg}line")
    assert len(lines) == 60
    assert float(lines[-1].get("x2")) == pytest.approx(float(strokes.p1[-1, 1]) + 0.5, abs=1e-3)
    saved = json.loads((out / "metrics.json").read_text())
    for key in ("l2", "l2_255", "psnr", "ssim", "strokes", "seconds", "cumulative_reward"):
        assert key in saved
    assert saved["l2_255"] == pytest.approx(saved["l2"] * 255**2)


def test_batches_hold_many_windows_on_a_large_image():
    target = _target(synthetic_images(1, size=240, seed=0)[0])
    painter = Painter(RandomAgent(seed=0), PainterConfig(scales=(1,)), seed=0)
    steps = []
    original = painter.agent.act
    painter.agent.act = lambda windows, decoder: (
        steps.append(windows.batch_size[0]),
        original(windows, decoder),
    )[1]
    result = painter.paint(target, 300)
    assert len(result.strokes) == 300
    assert max(steps) >= 9  # 240 x 240 holds at least a 3 x 3 grid of 41 px windows with margins
    # the stroke list re-rendered in order reproduces the canvas exactly: strokes of a batch commute
    assert torch.equal(result.strokes.render(), result.image)


def test_policy_agent_stops_on_a_negative_value(image):
    actor, critic = _tiny_policy(-1.0)
    result = Painter(PolicyAgent(actor, critic, stop="critic")).paint(_target(image), 40)
    assert len(result.strokes) == 0
    actor, critic = _tiny_policy(+1.0)
    result = Painter(PolicyAgent(actor, critic, stop="critic")).paint(_target(image), 40)
    assert len(result.strokes) == 40


def _loss_changes(strokes, target):
    """The image loss change of each stroke, replayed one by one from white."""
    from paint_rl.envs.sim import l2_loss
    from paint_rl.render.raster import draw_strokes

    canvas = torch.ones_like(target)
    loss, changes = float(l2_loss(canvas[None], target[None])), []
    for i in range(len(strokes)):
        one = slice(i, i + 1)
        s = strokes
        draw_strokes(canvas, s.p0[one], s.p1[one], s.width[one], s.color[one], float(s.alpha[i]))
        new = float(l2_loss(canvas[None], target[None]))
        changes.append(new - loss)
        loss = new
    return torch.tensor(changes, dtype=torch.float64), loss


@pytest.mark.parametrize("proposals", [1, 4])
def test_the_gain_rule_paints_only_strokes_that_lower_the_loss(image, proposals):
    target = _target(image)[:, :41, :41]  # one window: the agent scores every pixel a stroke touches
    actor, critic = _tiny_policy(+1.0)  # a critic that would keep every window
    config = PainterConfig(scales=[1], window_steps=50)
    # the paper's rule: the critic keeps the windows, and the random policy's sampled strokes, in
    # their own colours, often raise the loss
    agent = PolicyAgent(actor, critic, sample=True, stop="critic")
    changes, _ = _loss_changes(Painter(agent, config, seed=0).paint(target, 200).strokes, target)
    assert len(changes) == 200 and int((changes > 1e-6).sum()) > 10
    # the gain rule: the window is the whole image, so the exact gain the agent scores is the
    # image's; no stroke raises the loss (beyond float32 rounding of the sum). (In a window inside a
    # larger image a stroke's edge may reach past the window, where it is not scored.)
    agent = PolicyAgent(actor, critic, sample=True, proposals=proposals, stop="gain", stop_ratio=0)
    result = Painter(agent, config, seed=0).paint(target, 200)
    changes, final = _loss_changes(result.strokes, target)
    assert 0 < len(changes) <= 200
    assert float(changes.max()) <= 1e-7 * final
    assert float(changes[:20].max()) < 0  # the first strokes clearly lower it


def test_the_gain_rule_paints_only_strokes_near_the_batch_mean():
    from paint_rl.envs.sim import ActionDecoder
    from tests.ssl_models import tiny_actor

    g = torch.Generator().manual_seed(0)
    windows = TensorDict(
        canvas=torch.rand(32, 3, 41, 41, generator=g),
        target=torch.rand(32, 3, 41, 41, generator=g),
        position=torch.rand(32, 2, generator=g) * 40,
        step_count=torch.zeros(32, 1, dtype=torch.int64),
        batch_size=[32],
    )
    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    agent = PolicyAgent(tiny_actor(), proposals=4, color="optimal", stop="gain", stop_ratio=0.5, seed=3)
    action, keep = agent.act(windows, decoder)
    from paint_rl.learn.search_bc import score_actions

    gain = score_actions(
        windows["canvas"], windows["target"], windows["position"], action[:, None], decoder, colors="own"
    )[0][:, 0]
    expected = (gain > 0) & (gain >= 0.5 * gain.clamp_min(0).mean())
    assert torch.equal(keep, expected) and 0 < int(keep.sum()) < 32
    with pytest.raises(ValueError, match="stop_ratio"):
        PolicyAgent(tiny_actor(), stop_ratio=-1)
    with pytest.raises(ValueError, match="stop"):
        PolicyAgent(tiny_actor(), stop="value")


def test_a_medium_without_batched_reads_gives_the_same_painting(image):
    target = _target(image)
    a = Painter(RandomAgent(seed=0), seed=0).paint(target, 80)
    b = Painter(RandomAgent(seed=0), seed=0).paint(target, 80, medium=MinimalMedium(*target.shape[1:]))
    assert torch.equal(a.image, b.image)


def test_threshold_stops_early(image):
    result = Painter(GreedyAgent(k=8), PainterConfig(loss_threshold=1.0)).paint(_target(image), 100)
    assert len(result.strokes) == 0


def test_error_driven_start_positions(image):
    target = _target(image)
    assert PainterConfig().start == "error"  # the default since session 16
    for start in ("error", "uniform"):
        result = Painter(RandomAgent(seed=0), PainterConfig(start=start), seed=0).paint(target, 30)
        assert len(result.strokes) == 30
        assert torch.equal(result.strokes.render(), result.image)
    with pytest.raises(ValueError, match="start must be"):
        Painter(RandomAgent(), PainterConfig(start="centre"))


def test_the_brush_starts_where_the_window_is_wrong():
    """``start="error"``: a new window's brush starts on a pixel drawn by its squared error, so in
    windows wrong only on a 4 x 4 patch every start lies on that patch; ``"uniform"`` anywhere."""
    canvas = torch.zeros(64, 3, 41, 41)
    target = canvas.clone()
    target[:, :, 30:34, 5:9] = 1.0
    starts = {}
    for start in ("error", "uniform"):
        painter = Painter(RandomAgent(seed=0), PainterConfig(start=start), seed=0)
        painter.generator = torch.Generator().manual_seed(0)  # paint() seeds it per run
        starts[start] = painter._start_positions(canvas, target)
    pos = starts["error"]
    assert bool(((pos[:, 0] >= 30) & (pos[:, 0] < 34) & (pos[:, 1] >= 5) & (pos[:, 1] < 9)).all())
    assert not bool(((starts["uniform"][:, 0] >= 30) & (starts["uniform"][:, 0] < 34)).all())


def test_default_scales_go_coarse_to_fine():
    cfg = PainterConfig()
    assert cfg.scales_for(800, 1000) == (8, 4, 2, 1)
    assert cfg.scales_for(400, 400) == (4, 2, 1)
    assert cfg.scales_for(200, 300) == (2, 1)
    assert cfg.scales_for(100, 100) == (2, 1)  # small images too: a coarse pass first
    assert cfg.scales_for(41, 60) == (2, 1)  # scale 2's windows reach past the image (read as 0)
    with pytest.raises(ValueError, match="coarse to fine"):
        PainterConfig(scales=(1, 2)).scales_for(100, 100)


# ---------------------------------------------------------------------- bad input
def test_image_smaller_than_a_window(tmp_path):
    with pytest.raises(ImageError, match="smaller than the 41 x 41 window"):
        paint_image(np.zeros((30, 200, 3), np.uint8), strokes=5)


def _cli(*args):
    return main(["paint", *map(str, args), "--no-progress", "--k", "8"])


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda p: p, id="missing"),
        pytest.param(lambda p: (p.write_text("hello, not an image"), p)[1], id="not-an-image"),
        pytest.param(lambda p: (p.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 50), p)[1], id="corrupt"),
        pytest.param(lambda p: (Image.new("RGB", (20, 20)).save(p, format="PNG"), p)[1], id="too-small"),
    ],
)
def test_bad_images_exit_2_and_leave_nothing(tmp_path, make, caplog):
    src = make(tmp_path / "bad.png")
    out = tmp_path / "out"
    assert _cli(src, "--strokes", 10, "--out", out) == 2
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == (["bad.png"] if src.exists() else [])
    assert "bad.png" in caplog.text


def test_decompression_bomb_guard(image_file, tmp_path, caplog):
    out = tmp_path / "out"
    assert _cli(image_file, "--strokes", 5, "--out", out, "--max-pixels", 1000) == 2
    assert "exceeds the limit" in caplog.text and not out.exists()


@pytest.mark.parametrize("mode", ["L", "RGBA", "I;16"])
def test_gray_rgba_and_16_bit_images_are_converted(tmp_path, image, mode):
    if mode == "I;16":
        gray = (image.mean(-1) * 257).astype(np.uint16)
        img = Image.fromarray(gray)
    else:
        img = Image.fromarray(image).convert(mode)
    src = tmp_path / "in.png"
    img.save(src)
    out = tmp_path / "out"
    assert _cli(src, "--strokes", 30, "--out", out, "--no-gif") == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["strokes"] == 30 and metrics["l2"] < metrics["initial_l2"]


def test_cli_success_and_existing_output(image_file, tmp_path):
    out = tmp_path / "out"
    assert _cli(image_file, "--strokes", 40, "--out", out, "--agent", "random", "--seed", 3) == 0
    assert set(p.name for p in out.iterdir()) == OUTPUTS
    first = (out / "strokes.npz").read_bytes()
    assert _cli(image_file, "--strokes", 40, "--out", out) == 2  # refuses to replace without --overwrite
    assert (out / "strokes.npz").read_bytes() == first
    assert json.loads((out / "metrics.json").read_text())["config"]["start"] == "error"  # the default
    assert _cli(image_file, "--strokes", 20, "--out", out, "--overwrite", "--no-gif") == 0
    assert json.loads((out / "metrics.json").read_text())["strokes"] == 20
    args = ("--agent", "random", "--start", "uniform", "--overwrite", "--no-gif")
    assert _cli(image_file, "--strokes", 20, "--out", out, *args) == 0
    assert json.loads((out / "metrics.json").read_text())["config"]["start"] == "uniform"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.png", "out"]  # no temporary folders left


def test_console_entry_exits_with_the_status_and_keeps_its_output(image_file, tmp_path):
    """``python -m paint_rl.cli`` runs :func:`paint_rl.cli.entry`, which ends a ``paint`` command
    with ``os._exit``: the status, the summary line on stdout and the outputs must all be there, and
    no resource-tracker warning on stderr."""
    import subprocess
    import sys

    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "paint_rl.cli",
        "paint",
        str(image_file),
        "--strokes",
        "30",
        "--out",
        str(out),
    ]
    done = subprocess.run([*cmd, "--agent", "random"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{out}: 30 strokes" in done.stdout  # printed, then flushed before the fast exit
    assert set(p.name for p in out.iterdir()) == OUTPUTS
    assert "painting:" in done.stderr  # the progress bar was drawn ...
    assert "leaked semaphore" not in done.stderr  # ... and its lock left nothing to clean up
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)  # out exists: refused
    assert again.returncode == 2
    assert "--overwrite" in again.stderr


def test_cli_usage_errors_exit_2(image_file):
    with pytest.raises(SystemExit) as exc:
        main(["paint", str(image_file), "--agent", "nonsense"])
    assert exc.value.code == 2
    assert _cli(image_file, "--strokes", -1) == 2


def test_scale_power_reaches_the_painter_and_bad_values_exit_2(image_file, tmp_path, caplog):
    out = tmp_path / "out"
    args = ("--agent", "random", "--strokes", 20, "--out", out, "--no-gif")
    assert _cli(image_file, *args, "--scale-power", 1) == 0
    config = json.loads((out / "metrics.json").read_text())["config"]
    assert config["scale_power"] == 1.0 and config["coarse_floor"] is True
    assert _cli(image_file, *args, "--overwrite", "--no-coarse-floor") == 0
    assert json.loads((out / "metrics.json").read_text())["config"]["coarse_floor"] is False
    for bad in ("-1", "nan", "inf"):
        assert _cli(image_file, *args, "--overwrite", "--scale-power", bad) == 2
    assert "--scale-power must be finite and >= 0" in caplog.text


def test_failure_while_writing_leaves_no_output(image_file, tmp_path, monkeypatch):
    import paint_rl.painter.painter as paint_mod

    def boom(*args, **kwargs):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(paint_mod, "write_timelapse", boom)
    out = tmp_path / "out"
    assert _cli(image_file, "--strokes", 20, "--out", out) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.png"]


def test_missing_checkpoint(image_file, tmp_path, caplog):
    missing = tmp_path / "none.pt"
    assert _cli(image_file, "--agent", "policy", "--checkpoint", missing, "--out", tmp_path / "o") == 2
    assert "no such checkpoint" in caplog.text
    assert not (tmp_path / "o").exists()


def test_a_file_that_is_not_a_checkpoint(image_file, tmp_path, caplog):
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    assert _cli(image_file, "--agent", "policy", "--checkpoint", junk, "--out", tmp_path / "o") == 2
    assert not (tmp_path / "o").exists()
    assert "junk.pt" in caplog.text


@pytest.fixture(scope="module")
def trained_checkpoint(tmp_path_factory):
    """A real (tiny) training run's checkpoint, exported as a policy file."""
    from hydra import compose, initialize_config_dir

    from paint_rl.train.checkpoint import export_policy
    from paint_rl.train.run import run
    from tests.test_train import CONF, TINY

    folder = tmp_path_factory.mktemp("images")
    for i, array in enumerate(synthetic_images(2, size=64, seed=5)):
        Image.fromarray(array).save(folder / f"img{i}.png")
    out = tmp_path_factory.mktemp("run")
    overrides = [
        f"out_dir={out}",
        *TINY,
        f"env.references={folder}",
        f"eval.images={folder}",
        "env.width_range=[1,8]",
    ]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        run(compose("config", overrides=overrides))
    return export_policy(out, out / "policy.pt")


def test_policy_checkpoint_paints(image_file, tmp_path, trained_checkpoint):
    data = torch.load(trained_checkpoint, weights_only=True)
    assert "optimizer" not in data and {"actor", "critic", "config"} <= data.keys()
    out = tmp_path / "out"
    assert _cli(image_file, "--checkpoint", trained_checkpoint, "--strokes", 25, "--out", out) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["agent"] == "policy" and metrics["strokes"] == 25
    assert metrics["config"]["width_range"] == [1.0, 8.0]  # the painter uses the policy's training widths
    assert float(StrokeList.load(out / "strokes.npz").width.max()) <= 8.0 * 8 + 1e-4


def test_checkpoint_of_another_config(image_file, tmp_path, trained_checkpoint, caplog):
    from paint_rl.train.checkpoint import save_checkpoint

    data = torch.load(trained_checkpoint, weights_only=True)
    data["config"] = data["config"].replace("layout: stacked", "layout: tiled")  # weights stay stacked
    data.pop("format")
    ckpt = save_checkpoint(tmp_path / "other.pt", data)
    assert _cli(image_file, "--checkpoint", ckpt, "--out", tmp_path / "o") == 2
    assert "incompatible checkpoint" in caplog.text
    assert not (tmp_path / "o").exists()


def test_checkpoint_without_weights_is_reported(image_file, tmp_path, caplog):
    from paint_rl.train.checkpoint import save_checkpoint

    ckpt = save_checkpoint(tmp_path / "empty.pt", {"config": "env: {}"})
    assert _cli(image_file, "--checkpoint", ckpt, "--out", tmp_path / "o") == 2
    assert "empty.pt" in caplog.text and "checkpoint" in caplog.text


def test_bundled_policy_loads_and_paints(image_file, tmp_path):
    from paint_rl.train.checkpoint import BUNDLED_POLICY

    assert BUNDLED_POLICY.is_file()
    agent = PolicyAgent.from_checkpoint()  # the bundled policy
    assert agent.options["canvas_size"] == 41
    out = tmp_path / "out"
    assert _cli(image_file, "--agent", "policy", "--strokes", 200, "--out", out, "--no-gif") == 0
    metrics = json.loads((out / "metrics.json").read_text())  # no --checkpoint: the bundled policy
    assert metrics["agent"] == "policy" and metrics["l2"] < metrics["initial_l2"]
    assert metrics["checkpoint"] == str(BUNDLED_POLICY)
    named = tmp_path / "named"
    argv = ("--checkpoint", "deterministic", "--proposals", 1, "--strokes", 50, "--out", named, "--no-gif")
    assert _cli(image_file, *argv) == 0
    assert json.loads((named / "metrics.json").read_text())["checkpoint"].endswith("policy_deterministic.pt")
    from paint_rl.painter.agents import (
        DEFAULT_PROPOSALS,
        DEFAULT_RETRIES,
        DEFAULT_SAMPLING,
        DEFAULT_STOP,
        DEFAULT_STOP_RATIO,
        DEFAULT_TEMPERATURE,
    )

    assert metrics["learned_search"] == {  # the run's search settings, the defaults here
        "proposals": DEFAULT_PROPOSALS,
        "temperature": DEFAULT_TEMPERATURE,
        "sampling": DEFAULT_SAMPLING,
        "retries": DEFAULT_RETRIES,
        "color": "optimal",
        "stop": DEFAULT_STOP,
        "stop_ratio": DEFAULT_STOP_RATIO,
    }


def test_optimal_colors_fit_the_target_under_the_stroke():
    from paint_rl.envs.sim import ActionDecoder
    from paint_rl.painter.agents import optimal_colors

    decoder = ActionDecoder(41, 20, (1.0, 12.0))
    canvas = torch.ones(2, 3, 41, 41)
    target = torch.empty(2, 3, 41, 41)
    target[0] = torch.tensor([0.2, 0.5, 0.7]).view(3, 1, 1)  # uniform: the best colour is the target's
    target[1] = torch.tensor([0.9, 0.1, 0.3]).view(3, 1, 1)
    position = torch.full((2, 2), 20.0)
    action = torch.tensor([[0.6, 0.4, 1.0, 0.0, 0.0, 0.0]] * 2)
    colors = optimal_colors(canvas, target, position, action, decoder)
    # close to the target's colour (the anti-aliased edge pulls the least-squares fit a little past it)
    assert torch.allclose(colors, target[:, :, 0, 0], atol=0.06)
    from paint_rl.envs.sim import l2_loss
    from paint_rl.render.raster import render_strokes

    p0, p1, width, _ = decoder(position, action)

    def loss_with(c):
        return l2_loss(render_strokes(canvas, p0, p1, width, c.clamp(0, 1)), target)

    best = loss_with(colors)
    assert (best <= loss_with(target[:, :, 0, 0]) + 1e-7).all()  # at least as good as the plain colour
    g = torch.Generator().manual_seed(0)
    for _ in range(20):  # and as any nearby colour
        assert (best <= loss_with(colors + 0.02 * torch.randn(2, 3, generator=g)) + 1e-7).all()


def test_policy_color_modes(image_file, tmp_path, trained_checkpoint):
    out = {}
    for mode in ("optimal", "policy"):
        folder = tmp_path / mode
        args = ("--checkpoint", trained_checkpoint, "--strokes", 60, "--out", folder, "--no-gif")
        assert _cli(image_file, *args, "--policy-color", mode, "--proposals", 1) == 0
        out[mode] = json.loads((folder / "metrics.json").read_text())
    # the same strokes' geometry, recoloured by least squares: never a worse fit on this image
    assert out["optimal"]["l2"] < out["policy"]["l2"]


def test_a_painter_config_takes_the_policy_s_stroke_options():
    options = {"width_range": (2.0, 9.0), "max_move": 7, "alpha": 0.5, "canvas_size": 33, "brush": "round"}
    config = PainterConfig.for_policy(options, max_windows=12)
    assert (config.width_range, config.max_move, config.alpha) == ((2.0, 9.0), 7, 0.5)
    assert config.window == 33 and config.max_windows == 12
    assert PainterConfig.for_policy({}, polish=0) == PainterConfig(polish=0)


def test_the_coarsest_scale_gets_enough_strokes_to_visit_the_canvas_once():
    cfg = PainterConfig()  # window 41, 10 strokes a window, s ** -2, the floor on
    scales = cfg.scales_for(400, 400)
    assert scales == (4, 2, 1)
    low = cfg.budgets(scales, 1000, 400, 400)  # 3 x 3 tiles of 164 px: 90 strokes, share only 47.6
    assert low[0] == 90 and abs(sum(low) - 1000) < 1e-9 and abs(low[1] / low[2] - 0.25) < 1e-12
    plain = PainterConfig(coarse_floor=False).budgets(scales, 1000, 400, 400)
    assert abs(plain[0] - 1000 / 21) < 1e-9 and abs(sum(plain) - 1000) < 1e-9
    assert cfg.budgets(scales, 3000, 400, 400) == PainterConfig(coarse_floor=False).budgets(
        scales, 3000, 400, 400
    )
    assert cfg.budgets(scales, 100, 400, 400)[0] == 50  # never more than half the budget
    assert cfg.budgets((1,), 100, 400, 400) == [100.0]  # one scale: nothing to move


def test_low_budgets_start_at_a_coarser_scale():
    cfg = PainterConfig()  # window 41, 10 strokes a window, the floor on
    assert cfg.tiles(2, 300, 451) == 4 * 6 and cfg.tiles(4, 300, 451) == 2 * 3
    # 451 x 300: scale 2's 24 tiles need 240 strokes; at 300 half the budget cannot pay them
    assert cfg.scales_for(300, 451) == (2, 1)
    assert cfg.scales_for(300, 451, 300) == (4, 2, 1)
    assert cfg.scales_for(300, 451, 480) == (2, 1)  # 240 = half of 480: the floor pays the visit
    assert cfg.scales_for(300, 451, 20_000) == (2, 1)
    # never a window wider than the short side: 328 px does not fit 300
    assert cfg.scales_for(300, 451, 10) == (4, 2, 1)
    assert cfg.scales_for(400, 400, 100) == (8, 4, 2, 1) and cfg.scales_for(400, 400, 1000) == (4, 2, 1)
    assert PainterConfig(coarse_floor=False).scales_for(300, 451, 300) == (2, 1)  # the floor's rule
    assert PainterConfig(scales=(2, 1)).scales_for(300, 451, 10) == (2, 1)  # explicit scales stay


def test_a_low_budget_paints_at_the_coarser_scale_and_metrics_say_so():
    target = torch.rand(3, 200, 200, generator=torch.Generator().manual_seed(0))
    painter = Painter(RandomAgent(seed=0), PainterConfig(polish=0), seed=0)
    result = painter.paint(target, 20)
    assert painter.scales == (4, 2, 1)  # 3 x 3 tiles of 82 px need 90 strokes, half of 20 is 10
    assert set(result.strokes.scale.tolist()) == {4, 2, 1}
    assert result.strokes.scale.tolist().count(4) == 10  # the floor: half the budget
    metrics = paint_image(
        target, agent=RandomAgent(seed=0), strokes=20, config=PainterConfig(polish=0), gif=False
    )
    assert metrics["scales"] == [4, 2, 1]


def test_window_origins_are_drawn_where_some_cells_have_no_error_at_all():
    # an error grid with a block of exact zeros (canvas equal to the target there): the integral
    # image's window sums over that block round to about -1e-12, which torch.multinomial refused
    g = torch.Generator().manual_seed(0)
    err = torch.rand(100, 125, generator=g, dtype=torch.float64) * 100
    err[40:70, 50:90] = 0
    painter = Painter(RandomAgent(seed=0), PainterConfig(), seed=0)
    painter.h, painter.w, painter.err = 800, 1000, err
    painter.generator = torch.Generator().manual_seed(0)
    origins = painter._sample_origins(1, torch.ones_like(err), 2048)
    assert origins.shape[1] == 2 and len(origins) > 100
    inside = (origins[:, 0] >= 40 * 8) & (origins[:, 0] + 41 <= 70 * 8)
    inside &= (origins[:, 1] >= 50 * 8) & (origins[:, 1] + 41 <= 90 * 8)
    assert not bool(inside.any())  # no window lies wholly where nothing is left to paint
