"""What the spatial actor's branch costs beside the paper's Gaussian actor, by the branch's shape.

The spatial mixture actor (``model=spatial``, ``model=spatial_prior``;
:class:`paint_rl.learn.spatial.SpatialActorNet`) runs the paper's trunk and then a branch over the
9 x 9 cells of the trunk's first feature map: a mixing convolution (``model.mix_kernel`` x
``model.mix_kernel``, ``model.mix_channels`` out; 3 x 3 at the trunk's 64 channels by default), the
trunk's global features added per cell, and a 1 x 1 head. This bench builds the Gaussian actor and
the prior mixture with each ``--branches`` shape (fresh weights: the time does not depend on their
values) and, in one run, alternating the order from round to round:

* counts each network's multiply-adds per window (convolutions and linear layers, from their shapes);
* times its forward pass on ``--batches`` observations (the painter's batches are 1 to 30 windows),
  ``--reps`` rounds of ``--iters`` calls, the median per call, and its ratio to the Gaussian's.

With ``--checkpoint PATH`` (a trained mixture) it also paints with that policy and with the bundled
one, each as ``paint-rl paint --agent policy`` runs it (K = 8, the gain rule; the painter config of
``paint-rl table3``), one after the other, the order alternating: the bundled sample with
``--sample-strokes`` strokes ``--pairs`` times, and, with ``--images``, ``--n`` seeded 400 x 400
patches (Table 3's protocol) with 1000 strokes each; total painting time, mean PSNR and cumulative
reward of each, and the time ratio.

One torch thread (``--threads``); ``malloc`` tuned as the commands tune it. Prints a table, writes
JSON (``--out``).

    PYTHONPATH=. python bench/spatial_branch.py [--branches 3x64,1x32,3x16,1x64] [--batches 2,20]
        [--reps 7] [--iters 30] [--checkpoint RUN [--pairs 2] [--images DIR --n 12]]
        [--out outputs/bench/spatial_branch.json]
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import write_json  # noqa: E402
from channels_last import alternating_ms  # noqa: E402

OBS = (12, 41, 41)


def multiply_adds(net: torch.nn.Module, obs_shape=OBS) -> int:
    """Multiply-adds of one window's forward pass through ``net``'s convolutions and linear layers
    (counted on an NCHW copy: the channels-last path calls the convolutions' functions, not the
    modules, so their hooks would not run)."""
    from paint_rl.learn.models import CNNTrunk

    net = copy.deepcopy(net)
    for m in net.modules():
        if isinstance(m, CNNTrunk):
            m.use_memory_format(torch.contiguous_format)
    total = 0

    def conv_hook(m, _inp, out):
        nonlocal total
        kh, kw = m.kernel_size
        total += out[0].numel() * (m.in_channels // m.groups) * kh * kw

    def linear_hook(m, _inp, out):
        nonlocal total
        total += out[0].numel() * m.in_features

    hooks = []
    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d):
            hooks.append(m.register_forward_hook(conv_hook))
        elif isinstance(m, torch.nn.Linear):
            hooks.append(m.register_forward_hook(linear_hook))
    with torch.no_grad():
        net(torch.zeros(1, *obs_shape))
    for h in hooks:
        h.remove()
    return total


def parse_branch(text: str) -> tuple[int, int]:
    kernel, channels = text.lower().split("x")
    return int(kernel), int(channels)


def networks(branches: list[str]) -> dict[str, torch.nn.Module]:
    """``{name: parameter network}``: the Gaussian actor's and the prior mixture's per branch shape."""
    from paint_rl.learn.models import make_actor
    from paint_rl.learn.search_bc import _params_net
    from paint_rl.learn.spatial import SpatialActorNet

    torch.manual_seed(0)
    nets = {"gaussian": _params_net(make_actor(OBS))[0].eval()}
    for b in branches:
        kernel, channels = parse_branch(b)
        nets[f"mixture {kernel}x{kernel}, {channels} ch"] = SpatialActorNet(
            OBS, prior=True, mix_kernel=kernel, mix_channels=channels
        ).eval()
    return nets


def painter_rows(checkpoint: str, pairs: int, strokes: int, images: str | None, n: int) -> list[dict]:
    """The bundled policy's and ``checkpoint``'s painters, alternating, on the sample and patches."""
    from runtime_target import painters

    from paint_rl.cli.paint import SAMPLE_IMAGE
    from paint_rl.envs.data import MAX_PIXELS, ImageSource
    from paint_rl.eval.table3 import cut_patches
    from paint_rl.painter.agents import PolicyAgent
    from paint_rl.painter.metrics import image_metrics
    from paint_rl.painter.painter import Painter, PainterConfig, _load_target

    config = PainterConfig.for_policy(PolicyAgent.from_checkpoint().options, polish=0)
    makers = {"bundled": painters()["policy"], "checkpoint": painters(checkpoint=checkpoint)["policy"]}
    cases = []
    sample, _ = _load_target(SAMPLE_IMAGE, MAX_PIXELS)
    cases.append(("sample", [(0, sample, strokes)] * pairs))
    if images:
        source = ImageSource.from_spec(images)
        source = source.subset(range(min(12, len(source))))
        cases.append((f"{n} patches", [(i, t, 1000) for i, _, t in cut_patches(source, n, 400, 0)]))
    rows = []
    for case, jobs in cases:
        totals = {name: {"seconds": 0.0, "psnr": [], "cumulative_reward": []} for name in makers}
        for j, (seed, target, budget) in enumerate(jobs):
            for name in list(makers) if j % 2 == 0 else list(reversed(makers)):
                result = Painter(makers[name](seed), config, seed=seed).paint(target, budget)
                m = image_metrics(result.image, result.target, initial_loss=result.initial_loss)
                totals[name]["seconds"] += result.seconds
                totals[name]["psnr"].append(m["psnr"])
                totals[name]["cumulative_reward"].append(m["cumulative_reward"])
            print(f"{case}: {j + 1}/{len(jobs)}", flush=True)
        row = {"case": case, "checkpoint": checkpoint}
        for name, t in totals.items():
            row[f"{name}/seconds"] = t["seconds"]
            row[f"{name}/psnr"] = sum(t["psnr"]) / len(t["psnr"])
            row[f"{name}/cumulative_reward"] = sum(t["cumulative_reward"]) / len(t["cumulative_reward"])
        row["time_ratio"] = row["checkpoint/seconds"] / row["bundled/seconds"]
        rows.append(row)
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--branches", default="3x64,1x32,3x16,1x64", help="comma list of KxC branch shapes")
    parser.add_argument("--batches", default="2,20", help="comma list of batch sizes")
    parser.add_argument("--reps", type=int, default=7)
    parser.add_argument("--iters", type=int, default=30)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--checkpoint", default=None, help="also paint with this policy and the bundled one")
    parser.add_argument("--pairs", type=int, default=2, help="painter: paintings of the sample by each")
    parser.add_argument("--sample-strokes", type=int, default=20_000)
    parser.add_argument("--images", default=None, help="painter: folder or file to cut patches from")
    parser.add_argument("--n", type=int, default=12, help="painter: how many patches")
    parser.add_argument("--out", default="outputs/bench/spatial_branch.json")
    args = parser.parse_args()
    try:
        branches = [b.strip() for b in args.branches.split(",") if b.strip()]
        shapes = [parse_branch(b) for b in branches]
        batches = [int(b) for b in args.batches.split(",") if b.strip()]
    except ValueError:
        parser.error("--branches are KxC (e.g. 1x32), --batches integers")
    if any(k < 1 or k % 2 == 0 or c < 1 for k, c in shapes):
        parser.error("--branches: an odd kernel >= 1 and channels >= 1, e.g. 3x64")
    if not batches or min(batches) < 1 or min(args.reps, args.iters, args.pairs, args.n) < 1:
        parser.error("--batches, --reps, --iters, --pairs and --n must be >= 1")
    torch.set_num_threads(args.threads)
    from paint_rl.cli.allocator import tune_allocator

    tune_allocator()
    nets = networks(branches)
    macs = {name: multiply_adds(net) for name, net in nets.items()}
    gen = torch.Generator().manual_seed(0)
    rows = []
    for batch in batches:
        x = torch.rand((batch, *OBS), generator=gen)
        with torch.no_grad():
            ms = alternating_ms(nets, args.reps, args.iters, lambda n, x=x: n(x))
        for name in nets:
            t = ms[f"{name}_ms"]
            rows.append(
                {
                    "network": name,
                    "batch": batch,
                    "multiply_adds": macs[name],
                    "ms": t,
                    "ratio_to_gaussian": t / ms["gaussian_ms"],
                }
            )
    print("\n| network | multiply-adds per window | batch | ms per pass | / Gaussian |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(
            f"| {r['network']} | {r['multiply_adds'] / 1e6:.2f} M | {r['batch']} | {r['ms']:.2f} "
            f"| {r['ratio_to_gaussian']:.2f} |"
        )
    painted = []
    if args.checkpoint:
        painted = painter_rows(args.checkpoint, args.pairs, args.sample_strokes, args.images, args.n)
        print("\n| case | bundled: PSNR, cum. reward, s | checkpoint: PSNR, cum. reward, s | time ratio |")
        print("| --- | --- | --- | ---: |")
        for r in painted:
            cells = [
                f"{r[f'{k}/psnr']:.2f} dB, {r[f'{k}/cumulative_reward']:.3f} %, {r[f'{k}/seconds']:.1f}"
                for k in ("bundled", "checkpoint")
            ]
            print(f"| {r['case']} | {cells[0]} | {cells[1]} | {r['time_ratio']:.2f} |")
    write_json(args.out, {"threads": args.threads, "obs_shape": list(OBS), "rows": rows, "painter": painted})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
