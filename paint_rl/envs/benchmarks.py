"""The paper's two benchmarks and the ``paint-rl evaluate`` command.

* Benchmark 1: paint a held-out 41 x 41 patch starting from a patch of *another* image.
* Benchmark 2: paint a held-out patch starting from a blank (white) canvas.

Each benchmark is a fixed, seeded set of targets, start canvases and brush positions cut from the
held-out built-in images (:data:`paint_rl.envs.data.BUILTIN_HELDOUT`), painted with the critic condition on
(``t_min = 5``) for ``max_steps = 50`` strokes by the deterministic policy. The score is the average
cumulative reward in percent: ``100 * (L_0 - L_T) / L_0`` with ``T`` the step at which the episode
ended (the stroke that triggered the critic condition is counted: it is on the canvas). Scores after
the first ``k`` strokes (``report_steps``) are reported too.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.envs import RewardSum
from torchrl.envs.utils import ExplorationType, set_exploration_type

from paint_rl.envs.data import ImageSource, PatchBank, redraw_same_image
from paint_rl.envs.painting_env import make_env
from paint_rl.render.images import to_uint8

log = logging.getLogger(__name__)

__all__ = ["Benchmark", "evaluate", "evaluate_benchmarks", "make_benchmark", "make_validation_sets"]

BENCHMARK_KINDS = {1: "image", 2: "blank"}


@dataclass
class Benchmark:
    """A fixed benchmark set: ``target`` and ``canvas`` ``(N, 3, S, S)`` in [0, 1], ``position`` ``(N, 2)``."""

    name: str
    target: Tensor
    canvas: Tensor
    position: Tensor

    def __len__(self) -> int:
        return int(self.target.shape[0])


def make_benchmark(
    kind: int, n: int = 1000, seed: int = 0, source: ImageSource | None = None, patch_size: int = 41
) -> Benchmark:
    """The fixed set of Benchmark ``kind`` (1: start from another image's patch, 2: blank start).

    Args:
        kind: 1 or 2.
        n: patches in the set.
        seed: seed of the patch cuts and brush positions; the same seed gives the same set.
        source: images to cut from (default: the held-out built-in images).
        patch_size: patch side in pixels.
    """
    if kind not in BENCHMARK_KINDS:
        raise ValueError(f"benchmark kind must be 1 or 2, got {kind!r}")
    if n < 1:
        raise ValueError(f"a benchmark needs n >= 1 patches, got {n}")
    source = source if source is not None else ImageSource.builtin().split()[1]
    bank = PatchBank.build(source, n, patch_size=patch_size, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    order = torch.randperm(n, generator=gen)  # PatchBank cuts image by image: shuffle the order
    target = bank.get(order)
    ids = bank.image_ids[order]
    if kind == 2:
        canvas = torch.ones_like(target)
    else:
        starts = PatchBank.build(source, n, patch_size=patch_size, seed=seed + 1)
        pick = torch.randint(len(starts), (n,), generator=gen)
        if starts.image_ids.unique().numel() > 1:  # prefer a start patch from another image
            redraw = lambda: torch.randint(len(starts), (n,), generator=gen)  # noqa: E731
            pick = redraw_same_image(pick, starts.image_ids, ids, redraw, 32, stop_early=True)
        canvas = starts.get(pick)
    position = torch.rand((n, 2), generator=gen) * (patch_size - 1)
    return Benchmark(f"benchmark{kind}", target, canvas, position)


def make_validation_sets(source: ImageSource, n: int, seed: int, patch_size: int = 41) -> list[Benchmark]:
    """Both start kinds' sets cut as the benchmarks are, from ``source`` (training images, or others
    that are not the benchmarks'), named ``val1`` and ``val2``: for model selection, never the
    benchmark sets."""
    sets = [make_benchmark(k, n, seed, source, patch_size=patch_size) for k in (1, 2)]
    for bench in sets:
        bench.name = bench.name.replace("benchmark", "val")
    return sets


@torch.no_grad()
def evaluate(
    policy: Callable[[TensorDictBase], TensorDictBase],
    benchmark: Benchmark,
    *,
    max_steps: int = 50,
    t_min: int = 5,
    report_steps: Sequence[int] = (10, 20, 50),
    layout: str = "stacked",
    obs_size: int = 41,
    batch_size: int = 50,
    device: str | torch.device = "cpu",
    env_kwargs: dict | None = None,
    progress: Callable[[int], object] | None = None,
) -> dict[str, float]:
    """Mean cumulative reward (%) of ``policy`` on ``benchmark``, deterministic, critic condition on.

    Returns ``{"score": ..., "score@10": ..., "length": ...}``: the score at episode end
    (``max_steps`` or the critic condition), the score after the first ``k`` strokes for each
    ``k`` in ``report_steps``, and the mean episode length.

    ``batch_size`` canvases are painted at a time. The rollout keeps every step's observations and
    canvases, about 20 MB per canvas over 50 steps: 500 at a time took 13 to 18 GB (two evaluations
    at once ran out of this machine's 24 GB), 50 take about 2 GB and run as fast on a CPU.
    ``progress(m)`` is called after each batch with its ``m`` canvases (a progress bar's ``update``).
    """
    n = len(benchmark)
    steps = sorted({int(k) for k in report_steps if 0 < int(k) <= max_steps} | {max_steps})
    totals = {k: 0.0 for k in steps}
    total_len = 0.0
    for lo in range(0, n, batch_size):
        hi = min(n, lo + batch_size)
        env = make_env(
            hi - lo,
            layout=layout,
            obs_size=obs_size,
            canvas_size=benchmark.target.shape[-1],
            max_steps=max_steps,
            t_min=t_min,
            critic_condition=True,
            references=_tiny_bank(benchmark),
            device=device,
            seed=0,
            **(env_kwargs or {}),
        )
        env.append_transform(RewardSum())
        state = TensorDict(
            target=benchmark.target[lo:hi],
            canvas=benchmark.canvas[lo:hi],
            position=benchmark.position[lo:hi],
            batch_size=[hi - lo],
        ).to(device)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            traj = env.rollout(
                max_steps,
                policy,
                tensordict=env.reset(state, set_state=True),
                auto_reset=False,
                break_when_any_done=False,
                break_when_all_done=True,
            )
        # Each canvas's first episode ends at its first done; a finished episode keeps its score.
        done = traj["next", "done"][..., 0]
        first_end = torch.where(done.any(-1), done.float().argmax(-1), done.shape[-1] - 1)
        episode_reward = traj["next", "episode_reward"][..., 0]
        for k in steps:
            at = torch.minimum(first_end, torch.full_like(first_end, k - 1))
            totals[k] += float(episode_reward.gather(-1, at[:, None]).sum())
        total_len += float(traj["next", "step_count"][..., 0].gather(-1, first_end[:, None]).sum())
        if progress is not None:
            progress(hi - lo)
    result = {"score": 100.0 * totals[max_steps] / n, "length": total_len / n}
    for k in steps:
        result[f"score@{k}"] = 100.0 * totals[k] / n
    return result


def _tiny_bank(benchmark: Benchmark) -> PatchBank:
    """A one-patch bank so that the evaluation env never cuts patches from images it does not need."""
    patch = to_uint8(benchmark.target[:1])
    return PatchBank(patch, torch.zeros(1, dtype=torch.long), ("benchmark",))


def evaluate_benchmarks(
    policy: Callable[[TensorDictBase], TensorDictBase],
    benchmarks: Sequence[Benchmark],
    **kwargs,
) -> dict[str, float]:
    """:func:`evaluate` on each benchmark, flattened into ``{"benchmark1/score": ..., ...}``."""
    out = {}
    for bench in benchmarks:
        for key, value in evaluate(policy, bench, **kwargs).items():
            out[f"{bench.name}/{key}"] = value
    return out
