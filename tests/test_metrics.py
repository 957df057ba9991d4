"""Image metrics: the torch SSIM against scikit-image's, and the import it no longer needs."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from paint_rl.painter.metrics import image_metrics, ssim

skimage_metrics = pytest.importorskip("skimage.metrics")


def _reference(a: np.ndarray, b: np.ndarray) -> float:
    """scikit-image's SSIM as the painter computed it before (largest odd window up to 7)."""
    win = min(7, *a.shape[:2])
    win -= 1 - win % 2
    return float(skimage_metrics.structural_similarity(a, b, channel_axis=2, data_range=1.0, win_size=win))


def _pairs():
    rng = np.random.default_rng(0)
    yield "random", rng.random((48, 64, 3)), rng.random((48, 64, 3))
    base = rng.random((37, 23, 3))  # non-square, odd sides
    yield "noisy", base, np.clip(base + rng.normal(0, 0.1, base.shape), 0, 1)
    yield "smallest", rng.random((7, 7, 3)), rng.random((7, 7, 3))
    yield "thin", rng.random((7, 30, 3)), rng.random((7, 30, 3))
    yield "window 5", rng.random((5, 40, 3)), rng.random((5, 40, 3))  # a side under 7: a smaller window
    flat = np.full((20, 30, 3), 0.4)
    yield "nearly flat", flat + rng.normal(0, 1e-3, flat.shape), flat + rng.normal(0, 1e-3, flat.shape)
    yield "identical", base, base


@pytest.mark.parametrize("name, a, b", list(_pairs()), ids=[p[0] for p in _pairs()])
def test_ssim_matches_scikit_image(name, a, b):
    a, b = a.astype(np.float32), b.astype(np.float32)  # what the painter passes
    assert ssim(a, b) == pytest.approx(_reference(a, b), abs=1e-4)
    # the same from (3, H, W) tensors
    ta, tb = torch.from_numpy(a).permute(2, 0, 1), torch.from_numpy(b).permute(2, 0, 1)
    assert ssim(ta, tb) == pytest.approx(_reference(a, b), abs=1e-4)


def test_ssim_on_real_images():
    import skimage.data

    astronaut = skimage.data.astronaut()[:400, :300].astype(np.float32) / 255  # non-square
    rng = np.random.default_rng(1)
    noisy = np.clip(astronaut + rng.normal(0, 0.05, astronaut.shape), 0, 1).astype(np.float32)
    coffee = skimage.data.coffee()[:400, :300].astype(np.float32) / 255
    blurred = (
        astronaut + np.roll(astronaut, 1, 0) + np.roll(astronaut, 1, 1) + np.roll(astronaut, -1, 0)
    ) / 4
    for other in (noisy, coffee, blurred.astype(np.float32)):
        assert ssim(astronaut, other) == pytest.approx(_reference(astronaut, other), abs=1e-4)
    # uint8 input is read as [0, 1]
    a8 = skimage.data.astronaut()[:64, :80]
    assert ssim(a8, a8[::-1].copy()) == pytest.approx(
        _reference(a8.astype(np.float32) / 255, a8[::-1].astype(np.float32) / 255), abs=1e-4
    )


def test_ssim_of_a_large_image_is_close_to_scikit_image():
    rng = np.random.default_rng(2)
    a = rng.random((300, 1000, 3), dtype=np.float32)
    b = np.clip(a + rng.normal(0, 0.2, a.shape), 0, 1).astype(np.float32)
    assert ssim(a, b) == pytest.approx(_reference(a, b), abs=1e-5)


def test_ssim_refuses_tiny_or_mismatched_images():
    with pytest.raises(ValueError, match="at least 3 x 3"):
        ssim(np.zeros((2, 9, 3)), np.zeros((2, 9, 3)))
    with pytest.raises(ValueError, match="differ in shape"):
        ssim(np.zeros((9, 9, 3)), np.zeros((9, 10, 3)))


def test_image_metrics_hold_the_torch_ssim():
    rng = np.random.default_rng(3)
    a, b = rng.random((3, 30, 40), dtype=np.float32), rng.random((3, 30, 40), dtype=np.float32)
    m = image_metrics(torch.from_numpy(a), torch.from_numpy(b), initial_loss=1.0)
    assert m["ssim"] == pytest.approx(_reference(a.transpose(1, 2, 0), b.transpose(1, 2, 0)), abs=1e-4)
    assert image_metrics(torch.from_numpy(a), torch.from_numpy(a))["ssim"] == pytest.approx(1.0, abs=1e-6)


def test_metrics_do_not_import_scikit_image():
    code = (
        "import sys, torch\n"
        "import paint_rl.painter.metrics as m\n"
        "m.image_metrics(torch.rand(3, 20, 20), torch.rand(3, 20, 20))\n"
        "print(sorted(n for n in sys.modules if n.split('.')[0] in ('skimage', 'scipy')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
