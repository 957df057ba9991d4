"""Channels-last (NHWC) against NCHW convolutions for the paper's CNN trunk, in one run.

``CNNTrunk`` runs its convolutions channels-last by default
(:meth:`paint_rl.learn.models.CNNTrunk.use_memory_format`: each forward pass convolves with
channels-last copies of its ordinary NCHW weights, and the outputs follow that layout). This bench
measures what that buys, against a copy of the same network run in NCHW, alternating the two so
that neither always runs first:

* ``forward``: the bundled actor's parameter network on ``--batches`` observations (the
  painter's batches are 1 to 30 windows; 512 is a training minibatch), ``--reps`` rounds of
  ``--iters`` calls, the median per call;
* ``train step``: forward and backward of a fresh actor trunk and head at batch 512, the median
  of ``--reps`` rounds of 3 steps;
* ``painter``: the windowed painter with the bundled policy at its defaults (``paint-rl paint
  --agent policy``) on ``--n`` seeded 400 x 400 patches cut from ``--images`` (Table 3's
  protocol, ``paint_rl.eval.table3.cut_patches``), 1000 strokes each, both layouts per patch,
  the order alternating; total painting time and mean cumulative reward.

The forward pass is also timed with the weights stored channels-last (``kept``: as the painter's
loaded policy keeps them since 2026-12-23, session 23, :func:`paint_rl.learn.models.keep_channels_last`,
so that each call convolves with the weights themselves instead of a copy; its outputs must equal
the copying trunk's to the bit, ``kept_identical``); the painter row's channels-last policy is
loaded that way.

It also checks that both layouts compute the same outputs (the largest difference relative to
the largest output). One torch thread; ``malloc`` tuned as the commands tune it. Prints a table,
writes JSON (``--out``).

    PYTHONPATH=. python bench/channels_last.py [--images DIR] [--n 8] [--batches 2,20,512]
        [--threads 1] [--out outputs/bench/channels_last.json]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import write_json  # noqa: E402

LAYOUTS = {"nchw": torch.contiguous_format, "channels_last": torch.channels_last}


def trunks(module: torch.nn.Module):
    from paint_rl.learn.models import CNNTrunk

    return [m for m in module.modules() if isinstance(m, CNNTrunk)]


def with_layout(
    module: torch.nn.Module, memory_format: torch.memory_format, *, keep: bool = False
) -> torch.nn.Module:
    """A copy of ``module`` whose CNN trunks use ``memory_format``, its convolution weights stored
    NCHW as in training (``keep``: channels-last, as the painter's loaded policy keeps them,
    :func:`paint_rl.learn.models.keep_channels_last`)."""
    from paint_rl.learn.models import keep_channels_last

    module = copy.deepcopy(module)
    for layer in module.modules():
        if isinstance(layer, torch.nn.Conv2d):
            layer.weight.data = layer.weight.data.contiguous()
    for trunk in trunks(module):
        trunk.use_memory_format(memory_format)
    return keep_channels_last(module) if keep else module


def alternating_ms(nets: dict, reps: int, iters: int, call) -> dict[str, float]:
    """``{name: median ms per call}`` of ``call(net)`` over ``reps`` rounds of ``iters`` calls,
    the order of ``nets`` alternating from round to round."""
    times = {name: [] for name in nets}
    for rep in range(reps):
        for name in list(nets) if rep % 2 == 0 else list(reversed(nets)):
            start = time.perf_counter()
            for _ in range(iters):
                call(nets[name])
            times[name].append((time.perf_counter() - start) / iters)
    return {f"{name}_ms": 1e3 * statistics.median(t) for name, t in times.items()}


def forward_rows(net: torch.nn.Module, batches: list[int], reps: int, iters: int, seed: int) -> list[dict]:
    gen = torch.Generator().manual_seed(seed)
    nets = {name: with_layout(net, fmt) for name, fmt in LAYOUTS.items()}
    nets["kept"] = with_layout(net, torch.channels_last, keep=True)
    rows = []
    for batch in batches:
        x = torch.rand((batch, *trunks(net)[0].obs_shape), generator=gen)
        with torch.no_grad():
            ref = nets["nchw"](x)
            out = nets["channels_last"](x)
            kept = nets["kept"](x)
            ref, out, kept = (ref[0], out[0], kept[0]) if isinstance(ref, tuple) else (ref, out, kept)
            diff = float((out - ref).abs().max() / ref.abs().max())
            ms = alternating_ms(nets, reps, iters, lambda n, x=x: n(x))
        row = {
            "what": f"forward, batch {batch}",
            "relative_difference": diff,
            "kept_identical": torch.equal(kept, out),
        }
        rows.append({**row, **ms})
    return rows


def train_row(reps: int, seed: int) -> dict:
    from paint_rl.learn.models import ACTION_DIM, CNNTrunk

    torch.manual_seed(seed)
    base = torch.nn.Sequential(CNNTrunk((12, 41, 41)), torch.nn.Linear(512, 2 * ACTION_DIM))
    nets = {name: with_layout(base, fmt) for name, fmt in LAYOUTS.items()}
    x = torch.rand((512, 12, 41, 41), generator=torch.Generator().manual_seed(seed))

    def step(net):
        net.zero_grad()
        net(x).square().mean().backward()

    grads = {}
    for name, net in nets.items():
        step(net)
        grads[name] = [p.grad.clone() for p in net.parameters()]
    diff = max(
        float((a - b).abs().max() / a.abs().max())
        for a, b in zip(grads["nchw"], grads["channels_last"], strict=True)
    )
    ms = alternating_ms(nets, reps, 3, step)
    return {"what": "train step, batch 512", "relative_difference": diff, **ms}


def painter_row(images: str, n: int, seed: int) -> dict:
    from runtime_target import painters

    from paint_rl.envs.data import ImageSource
    from paint_rl.eval.table3 import cut_patches
    from paint_rl.painter.agents import PolicyAgent
    from paint_rl.painter.metrics import image_metrics
    from paint_rl.painter.painter import Painter, PainterConfig

    config = PainterConfig.for_policy(PolicyAgent.from_checkpoint().options, polish=0)
    source = ImageSource.from_spec(images)
    patches = [t for _, _, t in cut_patches(source, n, 400, seed)]

    policy = painters()["policy"]  # the bundled policy as paint-rl paint runs it

    def agent(patch_seed: int, fmt):
        a = policy(patch_seed)  # loaded as the painter loads it: channels-last, its weights kept so
        if fmt is not torch.channels_last:
            a.actor = with_layout(a.actor, fmt)  # NCHW throughout, weights included
        return a

    Painter(agent(seed, torch.channels_last), config, seed=seed).paint(patches[0], 200)  # warm-up
    seconds = dict.fromkeys(LAYOUTS, 0.0)
    reward = {name: [] for name in LAYOUTS}
    for i, patch in enumerate(patches):
        order = list(LAYOUTS) if i % 2 == 0 else list(reversed(LAYOUTS))
        for name in order:
            result = Painter(agent(seed + i, LAYOUTS[name]), config, seed=seed + i).paint(patch, 1000)
            seconds[name] += result.seconds
            m = image_metrics(result.image, result.target, initial_loss=result.initial_loss)
            reward[name].append(m["cumulative_reward"])
        print(f"patch {i + 1}/{n}", flush=True)
    row = {"what": f"painter, {n} patches of 400 x 400, 1000 strokes", "relative_difference": None}
    row.update({f"{name}_ms": 1e3 * s for name, s in seconds.items()})
    row.update({f"{name}_cumulative_reward": statistics.fmean(r) for name, r in reward.items()})
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--images", default=None, help="painter: folder or file to cut patches from (none: skip)"
    )
    parser.add_argument("--n", type=int, default=8, help="painter: how many patches")
    parser.add_argument("--batches", default="2,20,512", help="forward: comma list of batch sizes")
    parser.add_argument("--reps", type=int, default=6)
    parser.add_argument("--iters", type=int, default=30, help="forward: calls per round")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="outputs/bench/channels_last.json")
    args = parser.parse_args()
    batches = [int(b) for b in args.batches.split(",") if b.strip()]
    if not batches or min(batches) < 1 or args.n < 1 or args.reps < 1 or args.iters < 1:
        parser.error("--batches, --n, --reps and --iters must be >= 1")
    torch.set_num_threads(args.threads)
    from paint_rl.cli.allocator import tune_allocator

    tune_allocator()
    from paint_rl.learn.search_bc import _params_net
    from paint_rl.painter.agents import PolicyAgent

    net = _params_net(PolicyAgent.from_checkpoint().actor)[0]
    rows = forward_rows(net, batches, args.reps, args.iters, args.seed)
    rows.append(train_row(args.reps, args.seed))
    if args.images:
        rows.append(painter_row(args.images, args.n, args.seed))

    print(
        "\n| what | NCHW | channels-last | NCHW / channels-last | channels-last, weights kept "
        "| outputs differ by |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        r["speedup"] = r["nchw_ms"] / r["channels_last_ms"]
        diff = "-" if r["relative_difference"] is None else f"{r['relative_difference']:.1e}"
        unit, scale = ("s", 1e-3) if r["what"].startswith("painter") else ("ms", 1.0)
        kept = f"{r['kept_ms'] * scale:.2f} {unit}" if "kept_ms" in r else "-"
        print(
            f"| {r['what']} | {r['nchw_ms'] * scale:.2f} {unit} | {r['channels_last_ms'] * scale:.2f} {unit} "
            f"| {r['speedup']:.2f} | {kept} | {diff} |"
        )
        if "nchw_cumulative_reward" in r:
            print(
                f"|   cumulative reward | {r['nchw_cumulative_reward']:.2f} % | "
                f"{r['channels_last_cumulative_reward']:.2f} % | | |"
            )
    write_json(args.out, {"threads": args.threads, "seed": args.seed, "images": args.images, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
