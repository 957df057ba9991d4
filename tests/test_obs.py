"""Observation views and the PaintObservation transform."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import check_env_specs

from paint_rl.envs.observation import (
    build_observation,
    crop_windows,
    global_view,
    observation_shape,
    stacked_to_tiled,
)
from paint_rl.envs.painting_env import make_env
from paint_rl.envs.transforms import PaintObservation


def reference_crop(images, centers, size, pad=0.0):
    """Crops by slicing a padded copy: the obvious implementation."""
    m = size // 2 + 8  # margin for centres up to 8 px outside the canvas
    padded = F.pad(images, (m, m, m, m), value=pad)
    out = []
    for img, (r, c) in zip(padded, centers.round().long().tolist(), strict=True):
        r0, c0 = r + m - size // 2, c + m - size // 2
        out.append(img[:, r0 : r0 + size, c0 : c0 + size])
    return torch.stack(out)


def test_crops_equal_padded_slices_including_outside_the_canvas():
    g = torch.Generator().manual_seed(0)
    for h, w, size in [(41, 41, 41), (60, 45, 41), (30, 50, 11)]:
        images = torch.rand(9, 3, h, w, generator=g)
        # Centres on the border, in the corners and beyond the canvas.
        centers = torch.rand(9, 2, generator=g) * torch.tensor([h + 4.0, w + 4.0]) - 2.0
        centers[0] = torch.tensor([0.0, 0.0])
        centers[1] = torch.tensor([h - 1.0, w - 1.0])
        assert torch.equal(crop_windows(images, centers, size), reference_crop(images, centers, size))
        assert torch.equal(
            crop_windows(images, centers, size, 0.5), reference_crop(images, centers, size, 0.5)
        )


def test_crop_is_centred_on_the_brush():
    images = torch.rand(2, 3, 41, 41)
    centers = torch.tensor([[7.4, 30.6], [0.0, 40.0]])
    crops = crop_windows(images, centers, 41)
    assert torch.equal(crops[0, :, 20, 20], images[0, :, 7, 31])
    assert torch.equal(crops[1, :, 20, 20], images[1, :, 0, 40])
    assert (crops[1, :, :20] == 0).all() and (crops[1, :, :, 21:] == 0).all()


def test_global_view():
    images = torch.rand(3, 3, 82, 123)
    view = global_view(images, 41)
    assert view.shape == (3, 3, 41, 41)
    assert torch.allclose(view[:, :, 0, 0], images[:, :, 0:2, 0:3].mean(dim=(-1, -2)))
    same = torch.rand(2, 3, 41, 41)
    assert torch.equal(global_view(same, 41), same)
    small = global_view(torch.rand(1, 3, 20, 20), 41)  # upsampled when smaller
    assert small.shape == (1, 3, 41, 41) and small.min() >= 0 and small.max() <= 1


def test_stacked_and_tiled_carry_the_same_pixels():
    g = torch.Generator().manual_seed(1)
    canvas, target = torch.rand(5, 3, 41, 41, generator=g), torch.rand(5, 3, 41, 41, generator=g)
    position = torch.rand(5, 2, generator=g) * 40
    stacked = build_observation(canvas, target, position, layout="stacked")
    tiled = build_observation(canvas, target, position, layout="tiled")
    assert stacked.shape == (5, *observation_shape("stacked")) == (5, 12, 41, 41)
    assert tiled.shape == (5, *observation_shape("tiled")) == (5, 3, 82, 82)
    assert torch.equal(stacked_to_tiled(stacked), tiled)
    # The tiles: crops on top (canvas, target), global views below.
    assert torch.equal(tiled[:, :, :41, :41], crop_windows(canvas, position))
    assert torch.equal(tiled[:, :, :41, 41:], crop_windows(target, position))
    assert torch.equal(tiled[:, :, 41:, :41], canvas)
    assert torch.equal(tiled[:, :, 41:, 41:], target)
    assert sorted(stacked.flatten().tolist()) == sorted(tiled.flatten().tolist())


def test_bad_layout():
    with pytest.raises(ValueError, match="layout"):
        observation_shape("grid")
    with pytest.raises(ValueError, match="layout"):
        PaintObservation(layout="grid")
    with pytest.raises(ValueError, match="in_keys"):
        PaintObservation(in_keys=("canvas",))


@pytest.mark.parametrize("layout", ["stacked", "tiled"])
def test_transform_on_env_declares_its_spec(bank, layout):
    env = make_env(3, layout=layout, references=bank, seed=0)
    check_env_specs(env)
    spec = env.observation_spec["observation"]
    assert spec.shape == (3, *observation_shape(layout))
    td = env.rollout(4)
    obs = td["observation"]
    assert obs.shape == (3, 4, *observation_shape(layout))
    assert spec.is_in(obs[:, 0])
    expected = build_observation(td["canvas"][:, 2], td["target"][:, 2], td["position"][:, 2], layout=layout)
    assert torch.equal(obs[:, 2], expected)


def test_transform_on_a_replay_buffer():
    g = torch.Generator().manual_seed(2)
    data = TensorDict(
        {
            "canvas": torch.rand(4, 6, 3, 41, 41, generator=g),
            "target": torch.rand(4, 6, 3, 41, 41, generator=g),
            "position": torch.rand(4, 6, 2, generator=g) * 40,
        },
        batch_size=(4, 6),
    )
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=8, transform=PaintObservation())
    rb.extend(data.reshape(-1))
    sample = rb.sample()
    assert sample["observation"].shape == (8, 12, 41, 41)
    expected = build_observation(sample["canvas"], sample["target"], sample["position"])
    assert torch.equal(sample["observation"], expected)
    # Leading batch dims are kept when called directly.
    out = PaintObservation(layout="tiled")(data.clone())
    assert out["observation"].shape == (4, 6, 3, 82, 82)
