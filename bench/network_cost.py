"""What the policy network's pass costs at the painter's batch sizes, against narrower trunks.

A smaller network distilled from the bundled policy would only pay if its pass were much cheaper
at the batches the windowed painter hands over (1 to 2 windows at the coarsest scale of a Table 3
patch, 5 to 7 at the next, 12 to 23 at the finest). This times, in one process, the bundled
policy's network (the paper's trunk: 64 channels, 512 units) and untrained trunks of the same
shape with fewer channels and units (``--shapes``), each as the painter calls it
(:func:`paint_rl.learn.search_bc.actor_params`, weights stored channels-last as the painter loads
them), on random observations of each batch size. Per network and batch: the median over
``--repeats`` rounds of ``--calls`` calls, in ms per call, and its ratio to the bundled network's
at the same batch. Multiply-adds per window are printed beside.

    PYTHONPATH=. python bench/network_cost.py [--batches 1,2,8,20] [--shapes 16x128,8x64]
        [--calls 200] [--repeats 5] [--threads 1] [--out outputs/bench/network_cost.json]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from _report import write_json


def multiply_adds(actor, obs_shape) -> int:
    """Multiply-adds of one window's pass through the actor's convolutions and linear layers
    (counted on a copy whose trunks run NCHW, so that every layer goes through its module)."""
    import copy

    from paint_rl.learn.models import CNNTrunk

    actor = copy.deepcopy(actor)
    for m in actor.modules():
        if isinstance(m, CNNTrunk):
            m.use_memory_format(torch.contiguous_format)
    total, hooks = 0, []

    def count(module, inputs, output):
        nonlocal total
        if isinstance(module, torch.nn.Conv2d):
            k = module.in_channels // module.groups * module.kernel_size[0] * module.kernel_size[1]
            total += output[0].numel() * k
        elif isinstance(module, torch.nn.Linear):
            total += module.in_features * module.out_features

    for m in actor.modules():
        if isinstance(m, torch.nn.Conv2d | torch.nn.Linear):
            hooks.append(m.register_forward_hook(count))
    from paint_rl.learn.search_bc import actor_params

    with torch.no_grad():
        actor_params(actor, torch.zeros(1, *obs_shape))
    for h in hooks:
        h.remove()
    return total


def time_calls(actor, obs: torch.Tensor, calls: int, repeats: int) -> float:
    """Median ms per call of ``actor_params(actor, obs)`` over ``repeats`` rounds of ``calls``."""
    from paint_rl.learn.search_bc import actor_params

    with torch.no_grad():
        for _ in range(max(10, calls // 10)):  # warm-up
            actor_params(actor, obs)
        rounds = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(calls):
                actor_params(actor, obs)
            rounds.append((time.perf_counter() - t0) / calls * 1e3)
    return statistics.median(rounds)


def parse_shapes(text: str) -> list[tuple[int, int]]:
    try:
        shapes = [tuple(int(v) for v in part.split("x")) for part in text.split(",") if part.strip()]
    except ValueError:
        shapes = []
    if not shapes or any(len(s) != 2 or min(s) < 1 for s in shapes):
        raise argparse.ArgumentTypeError(f"shapes are CHANNELSxUNITS, e.g. 16x128,8x64; got {text!r}")
    return shapes


def parse_batches(text: str) -> list[int]:
    try:
        batches = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        batches = []
    if not batches or min(batches) < 1:
        raise argparse.ArgumentTypeError(f"batches are positive integers, e.g. 1,2,8,20; got {text!r}")
    return batches


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=parse_batches, default=[1, 2, 8, 20])
    parser.add_argument("--shapes", type=parse_shapes, default=[(16, 128), (8, 64)])
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/bench/network_cost.json")
    args = parser.parse_args()
    if args.calls < 1 or args.repeats < 1 or args.threads < 1:
        parser.error("--calls, --repeats and --threads must be >= 1")
    torch.set_num_threads(args.threads)
    from paint_rl.envs.observation import observation_shape
    from paint_rl.learn.models import keep_channels_last, make_actor
    from paint_rl.painter.agents import PolicyAgent

    bundled = PolicyAgent.from_checkpoint()
    shape = observation_shape(bundled.layout, bundled.size)
    torch.manual_seed(args.seed)
    nets = {"bundled (64 x 512)": bundled.actor}
    for channels, hidden in args.shapes:
        nets[f"{channels} x {hidden}"] = keep_channels_last(
            make_actor(shape, channels=channels, hidden=hidden)
        )
    generator = torch.Generator().manual_seed(args.seed)
    results = {name: {"multiply_adds": multiply_adds(net, shape), "ms": {}} for name, net in nets.items()}
    for batch in args.batches:
        obs = torch.rand((batch, *shape), generator=generator)
        for name, net in nets.items():  # the networks in turn at each batch, so drift hits all alike
            results[name]["ms"][str(batch)] = time_calls(net, obs, args.calls, args.repeats)
    base = results["bundled (64 x 512)"]["ms"]
    print(
        f"torch threads {args.threads}; median of {args.repeats} x {args.calls} calls, ms per call (ratio to bundled)"
    )
    print("| network | multiply-adds / window | " + " | ".join(f"batch {b}" for b in args.batches) + " |")
    print("| --- | ---: |" + " ---: |" * len(args.batches))
    for name, r in results.items():
        cells = " | ".join(
            f"{r['ms'][str(b)]:.3f} ({r['ms'][str(b)] / base[str(b)]:.2f})" for b in args.batches
        )
        print(f"| {name} | {r['multiply_adds']:,} | {cells} |")
    write_json(
        args.out,
        {
            "threads": args.threads,
            "calls": args.calls,
            "repeats": args.repeats,
            "batches": args.batches,
            "networks": results,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
