"""The paper's two benchmarks and the ``paint-rl evaluate`` command.

* Benchmark 1: paint a held-out 41 x 41 patch starting from a patch of *another* image.
* Benchmark 2: paint a held-out patch starting from a blank (white) canvas.

Each benchmark is a fixed, seeded set of targets, start canvases and brush positions cut from the
held-out built-in images (:data:`paint_rl.data.BUILTIN_HELDOUT`), painted with the critic condition on
(``t_min = 5``) for ``max_steps = 50`` strokes by the deterministic policy. The score is the average
cumulative reward in percent: ``100 * (L_0 - L_T) / L_0`` with ``T`` the step at which the episode
ended (the stroke that triggered the critic condition is counted: it is on the canvas). Scores after
the first ``k`` strokes (``report_steps``) are reported too.
"""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from paint_rl.data import ImageSource, PatchBank
from paint_rl.env import make_env

log = logging.getLogger(__name__)

__all__ = ["Benchmark", "add_arguments", "evaluate", "make_benchmark", "random_policy", "run"]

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
            for _ in range(32):
                same = starts.image_ids[pick] == ids
                if not same.any():
                    break
                pick = torch.where(same, torch.randint(len(starts), (n,), generator=gen), pick)
        canvas = starts.get(pick)
    position = torch.rand((n, 2), generator=gen) * (patch_size - 1)
    return Benchmark(f"benchmark{kind}", target, canvas, position)


def random_policy(seed: int = 0) -> Callable[[TensorDictBase], TensorDictBase]:
    """A uniform random policy on ``[0, 1]^6`` (seeded), the baseline of every evaluation."""
    gen = torch.Generator().manual_seed(seed)

    def policy(td: TensorDictBase) -> TensorDictBase:
        td.set("action", torch.rand((*td.batch_size, 6), generator=gen).to(td.device))
        return td

    return policy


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
    batch_size: int = 500,
    device: str | torch.device = "cpu",
    env_kwargs: dict | None = None,
) -> dict[str, float]:
    """Mean cumulative reward (%) of ``policy`` on ``benchmark``, deterministic, critic condition on.

    Returns ``{"score": ..., "score@10": ..., "length": ...}``: the score at episode end
    (``max_steps`` or the critic condition), the score after the first ``k`` strokes for each
    ``k`` in ``report_steps``, and the mean episode length.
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
        state = TensorDict(
            target=benchmark.target[lo:hi],
            canvas=benchmark.canvas[lo:hi],
            position=benchmark.position[lo:hi],
            batch_size=[hi - lo],
        ).to(device)
        td = env.reset(state, set_state=True)
        alive = torch.ones(hi - lo, dtype=torch.bool, device=device)
        cumulative = torch.zeros(hi - lo, device=device)
        length = torch.zeros(hi - lo, device=device)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for t in range(1, max_steps + 1):
                td = env.step(policy(td))
                reward = td["next", "reward"].reshape(-1)
                cumulative += torch.where(alive, reward, torch.zeros_like(reward))
                length += alive.float()
                alive &= ~td["next", "done"].reshape(-1)
                if t in totals:
                    totals[t] += float(cumulative.sum())
                if not alive.any():
                    for k in steps:
                        if k > t:
                            totals[k] += float(cumulative.sum())
                    break
                td = step_mdp(td)
        total_len += float(length.sum())
    result = {"score": 100.0 * totals[max_steps] / n, "length": total_len / n}
    for k in steps:
        result[f"score@{k}"] = 100.0 * totals[k] / n
    return result


def _tiny_bank(benchmark: Benchmark) -> PatchBank:
    """A one-patch bank so that the evaluation env never cuts patches from images it does not need."""
    patch = (benchmark.target[:1] * 255).round().to(torch.uint8)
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


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="checkpoint file (.pt) or run folder holding checkpoints/")
    parser.add_argument("--out", required=True, help="JSON file to write")
    parser.add_argument("--n", type=int, default=1000, help="patches per benchmark (default 1000)")
    parser.add_argument("--seed", type=int, default=1234, help="seed of the benchmark sets")
    parser.add_argument("--max-steps", type=int, default=50, help="strokes per episode")
    parser.add_argument("--t-min", type=int, default=5, help="critic condition threshold")
    parser.add_argument(
        "--images", default=None, help="image folder/file to cut from (default: held-out built-ins)"
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--proposals",
        default="1",
        help="learned search: score the best of K policy proposals (its mean among them), exactly; a "
        "comma list scores each K (default 1: the deterministic policy; 'policy' in the JSON is the first K)",
    )


def parse_proposals(text: str) -> list[int]:
    """``"1,8"`` -> ``[1, 8]`` (each K >= 1)."""
    try:
        ks = [int(part) for part in str(text).split(",") if part.strip()]
    except ValueError as exc:
        raise ValueError(f"--proposals must be a comma list of integers, got {text!r}") from exc
    if not ks or any(k < 1 for k in ks):
        raise ValueError(f"--proposals must list integers >= 1, got {text!r}")
    return ks


def run(args: argparse.Namespace) -> int:
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.checkpoint import load_policy

    actor, _, cfg = load_policy(args.checkpoint, device=args.device)
    source = ImageSource.from_spec(args.images) if args.images else None
    size = int(cfg["env"]["canvas_size"])
    benchmarks = [make_benchmark(k, args.n, args.seed, source, patch_size=size) for k in (1, 2)]
    env_cfg = cfg["env"]
    common = dict(
        max_steps=args.max_steps,
        t_min=args.t_min,
        layout=env_cfg["layout"],
        obs_size=int(env_cfg["obs_size"]),
        device=args.device,
        env_kwargs=env_stroke_kwargs(env_cfg),
    )
    import time

    from paint_rl.search_bc import proposal_policy

    by_k, seconds = {}, {}
    for k in parse_proposals(getattr(args, "proposals", "1")):
        policy = proposal_policy(
            actor,
            k,
            canvas_size=size,
            env_kwargs=common["env_kwargs"],
            layout=env_cfg["layout"],
            size=int(env_cfg["obs_size"]),
            seed=args.seed,
            device=args.device,
        )
        t0 = time.perf_counter()
        by_k[str(k)] = evaluate_benchmarks(policy, benchmarks, **common)
        seconds[str(k)] = time.perf_counter() - t0
        log.info(
            "proposals K=%d: benchmark 1 %.2f %%, benchmark 2 %.2f %% (%.1f s)",
            k,
            by_k[str(k)]["benchmark1/score"],
            by_k[str(k)]["benchmark2/score"],
            seconds[str(k)],
        )
    report = {
        "checkpoint": str(args.checkpoint),
        "n": args.n,
        "seed": args.seed,
        "max_steps": args.max_steps,
        "t_min": args.t_min,
        "policy": next(iter(by_k.values())),
        "proposals": by_k,
        "random": evaluate_benchmarks(random_policy(args.seed), benchmarks, **common),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    for who in ("policy", "random"):
        r = report[who]
        log.info(
            "%s: benchmark 1 %.2f %%, benchmark 2 %.2f %%", who, r["benchmark1/score"], r["benchmark2/score"]
        )
    log.info("wrote %s", out)
    return 0
