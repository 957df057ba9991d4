"""Shared fixtures: small, seeded reference data that needs no download and no data outside the repository."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from paint_rl.envs.data import PatchBank


class MinimalMedium:
    """A medium with only the three methods the painter requires (``draw``, ``read``, ``image``)
    and its ``shape``, over a :class:`~paint_rl.render.media.TensorMedium`: the generic code paths
    that do not know the tensor canvas."""

    def __init__(self, h: int, w: int):
        from paint_rl.render.media import TensorMedium

        self._m = TensorMedium(h, w)
        self.shape = self._m.shape

    def draw(self, *args):
        self._m.draw(*args)

    def read(self, *box):
        return self._m.read(*box)

    def image(self):
        return self._m.image().clone()


def synthetic_images(n: int = 3, size: int = 96, seed: int = 0) -> list[np.ndarray]:
    """Colourful test images: smooth gradients plus random discs."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] / size
    images = []
    for _ in range(n):
        img = np.stack([np.sin(6 * xx + rng.uniform(0, 6)), np.cos(5 * yy + rng.uniform(0, 6)), xx * yy], -1)
        img = (img - img.min()) / (img.max() - img.min())
        for _ in range(6):
            cy, cx, r = rng.uniform(0, size, 2).tolist() + [rng.uniform(5, 20)]
            img[(yy * size - cy) ** 2 + (xx * size - cx) ** 2 < r * r] = rng.uniform(0, 1, 3)
        images.append((img * 255).astype(np.uint8))
    return images


@pytest.fixture(scope="session")
def bank() -> PatchBank:
    from paint_rl.envs.data import ImageSource

    images = synthetic_images()
    source = ImageSource(
        tuple(f"synthetic{i}" for i in range(len(images))), tuple((lambda a=a: a) for a in images)
    )
    return PatchBank.build(source, 256, patch_size=41, seed=0)


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)
