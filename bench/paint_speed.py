"""Runtime painter speed: a 1000 x 800 image painted with 20,000 strokes.

Each agent runs in its own subprocess (so that its peak memory is its own) on the same image:

* ``random``: uniform random actions (the painter's own cost: windows, rendering, bookkeeping);
* ``policy``: an actor-critic of the paper's shape (conv 64x8x8/4, 64x4x4/2, 64x3x3/1, fc 512),
  untrained, with a critic that never stops a window, so that every stroke costs one actor and
  one critic forward pass, as a trained policy would; the networks come from ``paint_rl.learn.models``
  when that module exists, else from a stand-in of the same shape defined here (timing only);
* ``bundled``: the bundled trained policy, as ``paint-rl paint`` runs it (its critic stops windows,
  its strokes get their least-squares colour);
* ``greedy``: the default agent, the whole-image greedy search (``paint_rl.painter.stroke_search``);
* ``greedy-window``: the greedy search inside 41 x 41 windows (``k`` candidates per stroke, half
  with random colours; the default agent before issue 13).

For each agent it also times writing the outputs (PNG, stroke list, SVG, time-lapse GIF) and, with
``--command``, the whole ``paint-rl paint`` command in a fresh process (imports and outputs
included) on the same image saved as a PNG.

Prints a table (wall time, strokes/s, peak memory, quality) and writes JSON (``--out``).
Targets: at most 10 s for the learned painter on a 2-core CPU (issue 5; the paper: 30 s on a GTX
1080); the whole command with the default agent in at most 5 s, its time-lapse at most 10 % of
it, PSNR at least the windowed greedy search's (issue 13). ``--device cuda`` (or ``auto``) runs
the same on a GPU.

    PYTHONPATH=. python bench/paint_speed.py [--strokes 20000] [--agents random,policy,greedy] [--command]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import torch


def _image(height: int, width: int):
    import skimage.data
    from skimage.transform import resize

    return resize(skimage.data.coffee(), (height, width), anti_aliasing=True).astype("float32")


def _policy(device):
    from torch import nn

    obs_shape = (12, 41, 41)
    try:
        from paint_rl.learn.models import make_models

        actor, critic = make_models(obs_shape)
        source = "paint_rl.learn.models"
    except ImportError:
        from tensordict.nn import NormalParamExtractor, TensorDictModule
        from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator

        def trunk():
            return nn.Sequential(
                nn.Conv2d(12, 64, 8, 4),
                nn.ReLU(),
                nn.Conv2d(64, 64, 4, 2),
                nn.ReLU(),
                nn.Conv2d(64, 64, 3, 1),
                nn.ReLU(),
                nn.Flatten(),
                nn.LazyLinear(512),
                nn.ReLU(),
            )

        net = nn.Sequential(trunk(), nn.Linear(512, 12), NormalParamExtractor())
        actor = ProbabilisticActor(
            TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"],
            out_keys=["action"],
            distribution_class=TanhNormal,
            distribution_kwargs={"low": 0.0, "high": 1.0},
        )
        critic = ValueOperator(nn.Sequential(trunk(), nn.Linear(512, 1)), in_keys=["observation"])
        source = "bench stand-in"
    # a critic that never stops a window: every stroke pays for both networks
    critic = _Positive(critic)
    from paint_rl.painter.agents import PolicyAgent

    agent = PolicyAgent(actor.to(device), critic.to(device))
    agent.check(device)  # also materialises lazy layers
    return agent, source


class _Positive(torch.nn.Module):
    def __init__(self, critic):
        super().__init__()
        self.critic = critic

    def forward(self, td):
        td = self.critic(td)
        td["state_value"] = td["state_value"].abs() + 1.0
        return td


def cnn_reference(device, batch: int = 256, repeats: int = 20) -> float:
    """Samples/s of the policy networks (actor + critic) on ``batch`` observations: the machine's
    speed right now, to read the wall times against (the machines here are shared)."""
    from tensordict import TensorDict

    agent, _ = _policy(device)
    td = TensorDict({"observation": torch.rand(batch, 12, 41, 41, device=device)}, batch_size=[batch])
    with torch.no_grad():
        agent.actor(td.clone())
        start = time.perf_counter()
        for _ in range(repeats):
            agent.critic(agent.actor(td.clone()))
        if device.type == "cuda":
            torch.cuda.synchronize(device)
    return batch * repeats / (time.perf_counter() - start)


def run_one(args) -> dict:
    from paint_rl.cli.allocator import tune_allocator
    from paint_rl.painter.agents import GreedyAgent, RandomAgent, make_agent
    from paint_rl.painter.painter import Painter, PainterConfig

    tune_allocator()  # as the paint-rl commands run (PAINT_RL_MALLOC=default: glibc's defaults)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device("cuda" if args.device == "auto" and torch.cuda.is_available() else args.device)
    if device.type == "auto":
        device = torch.device("cpu")
    target = torch.from_numpy(_image(args.height, args.width)).permute(2, 0, 1).contiguous()
    source = ""
    if args.only == "random":
        agent = RandomAgent(seed=0, device=device)
    elif args.only == "greedy":
        agent = make_agent("greedy", seed=0, k=args.k)
    elif args.only == "greedy-window":
        agent = GreedyAgent(k=args.k or 64, seed=0, device=device)
    elif args.only == "bundled":
        from paint_rl.painter.agents import PolicyAgent

        agent = PolicyAgent.from_checkpoint(device=device, color="optimal")
        source = "paint_rl/assets/policy.pt (least-squares colours, as paint-rl paint)"
    else:
        agent, source = _policy(device)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    painter = Painter(agent, PainterConfig(), device=device, seed=0, workers=args.workers_one)
    start = time.perf_counter()
    result = painter.paint(target, args.strokes)
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    wall = time.perf_counter() - start
    metrics = result.metrics()
    outputs = time_outputs(result)
    reference = cnn_reference(device) if args.only in ("policy", "bundled") else None
    return {
        "cnn_reference_samples_per_s": reference,
        "agent": args.only,
        "networks": source,
        "device": str(device),
        "threads": torch.get_num_threads(),
        "workers": getattr(painter, "strips", 1),
        "strokes": len(result.strokes),
        "wall_s": wall,
        "strokes_per_s": len(result.strokes) / wall,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rss_before_paint_mb": rss_before,
        "peak_cuda_mb": torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None,
        "l2_255": metrics["l2_255"],
        "psnr": metrics["psnr"],
        "ssim": metrics["ssim"],
        "cumulative_reward": metrics["cumulative_reward"],
        "outputs_s": outputs,
    }


def time_outputs(result) -> dict:
    """Seconds to write each output file of ``paint-rl paint`` (into a temporary folder)."""
    import tempfile

    from paint_rl.painter.painter import _to_png
    from paint_rl.render.strokes import write_svg, write_timelapse

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, write in (
            ("png", lambda: _to_png(result.image, tmp / "painting.png")),
            ("npz", lambda: result.strokes.save(tmp / "strokes.npz")),
            ("svg", lambda: write_svg(result.strokes, tmp / "painting.svg")),
            ("gif", lambda: write_timelapse(result.strokes, tmp / "timelapse.gif", runs=result.batches)),
        ):
            start = time.perf_counter()
            write()
            out[name] = time.perf_counter() - start
    return out


def time_command(
    args, agent: str, workers: int | None = 1, normal_exit: bool = False, threads: int | None = None
) -> dict:
    """Wall time of the whole ``paint-rl paint`` command (a fresh process) on the bench image.

    ``normal_exit``: run :func:`paint_rl.cli.main` and let the interpreter shut down as usual,
    instead of the console entry point's fast exit (the baseline of ``--compare-exit``).
    ``workers`` ``None`` or ``threads`` 0: the option is left out (the command's own default);
    ``threads`` ``None``: the bench's ``--threads``."""
    import tempfile

    from PIL import Image

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "image.png"
        Image.fromarray((_image(args.height, args.width) * 255).round().astype("uint8")).save(src)
        launch = ["-m", "paint_rl.cli"]
        if normal_exit:
            launch = ["-c", "import sys; from paint_rl.cli import main; sys.exit(main())"]
        cmd = [sys.executable, *launch, "paint", str(src), "--strokes", str(args.strokes)]
        cmd += [
            "--out",
            str(Path(tmp) / "out"),
            "--no-progress",
            "--agent",
            "policy" if agent == "bundled" else agent,
        ]
        threads = args.threads if threads is None else threads
        if threads:
            cmd += ["--threads", str(threads)]
        cmd += ["--workers", str(workers)] if agent == "greedy" and workers is not None else []
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
        load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
        start = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
        wall = time.perf_counter() - start
        if done.returncode != 0:
            sys.stderr.write(done.stderr)
            raise SystemExit(f"{agent}: paint-rl paint failed")
        metrics = json.loads((Path(tmp) / "out" / "metrics.json").read_text())
    return {
        "command_s": wall,
        "command_psnr": metrics["psnr"],
        "command_threads": metrics.get("threads"),
        "command_workers": metrics.get("workers", 1),
        "command_load": load,  # the one-minute load average when it started
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strokes", type=int, default=20_000)
    parser.add_argument("--height", type=int, default=800)
    parser.add_argument("--width", type=int, default=1000)
    parser.add_argument("--agents", default="random,policy,greedy")
    parser.add_argument(
        "--k", type=int, default=None, help="greedy candidates per stroke (default: the agent's)"
    )
    parser.add_argument("--command", action="store_true", help="also time the whole paint-rl paint command")
    parser.add_argument(
        "--compare-exit",
        type=int,
        default=0,
        metavar="N",
        help="with --command: also time N pairs of the command ending with the console entry's fast "
        "exit and with the interpreter's usual shutdown, alternately",
    )
    parser.add_argument(
        "--defaults",
        type=int,
        default=0,
        metavar="N",
        help="with --command: also time N pairs, alternately, of the command as a user types it (no "
        "--threads, no --workers: it measures how busy the machine is) and of it with --threads 1 "
        "(what the one-minute load average chose right after other work, before issue 13's fix)",
    )
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument(
        "--workers",
        default="1",
        help="greedy: comma-separated process counts to compare, e.g. 1,2 (strips, paint_rl.painter.strips)",
    )
    parser.add_argument("--workers-one", type=int, default=1, help=argparse.SUPPRESS)  # child process
    parser.add_argument("--out", default="outputs/bench/paint_speed.json")
    parser.add_argument("--only", default=None, help=argparse.SUPPRESS)  # child process: one agent
    args = parser.parse_args()
    if args.only:
        print(json.dumps(run_one(args)))
        return
    rows = []
    runs = [
        (agent, w)
        for agent in args.agents.split(",")
        for w in ([int(v) for v in args.workers.split(",")] if agent == "greedy" else [1])
    ]
    for agent, workers in runs:
        cmd = [sys.executable, __file__, "--only", agent, "--strokes", str(args.strokes)]
        cmd += ["--workers-one", str(workers)]
        cmd += ["--k", str(args.k)] if args.k else []
        cmd += ["--height", str(args.height), "--width", str(args.width), "--device", args.device]
        if args.threads:
            cmd += ["--threads", str(args.threads)]
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
        if done.returncode != 0:
            sys.stderr.write(done.stderr)
            raise SystemExit(f"{agent}: failed")
        row = json.loads(done.stdout.strip().splitlines()[-1])
        if args.command and agent in ("greedy", "greedy-window", "random", "bundled"):
            row.update(time_command(args, agent, workers))
            if args.compare_exit:
                pairs = [
                    (
                        time_command(args, agent, workers)["command_s"],
                        time_command(args, agent, workers, True)["command_s"],
                    )
                    for _ in range(args.compare_exit)
                ]
                row["command_fast_exit_s"] = [a for a, _ in pairs]
                row["command_normal_exit_s"] = [b for _, b in pairs]
            if args.defaults and agent == "greedy":
                row["command_defaults"] = [  # threads=0: no --threads option
                    (time_command(args, agent, None, threads=0), time_command(args, agent, None, threads=1))
                    for _ in range(args.defaults)
                ]
        rows.append(row)
    head = f"{'agent':8} {'device':6} {'thr':>3} {'wrk':>3} {'strokes':>7} {'wall s':>7} {'strokes/s':>9} {'peak MB':>8} {'MSE255':>7} {'PSNR':>6} {'SSIM':>5} {'cum %':>6}"
    print(f"paint {args.width} x {args.height}, {args.strokes} strokes")
    print(head)
    for r in rows:
        peak = r["peak_cuda_mb"] if r["peak_cuda_mb"] is not None else r["peak_rss_mb"]
        print(
            f"{r['agent']:8} {r['device']:6} {r['threads']:>3} {r.get('workers', 1):>3} {r['strokes']:>7} {r['wall_s']:>7.2f} "
            f"{r['strokes_per_s']:>9.0f} {peak:>8.0f} {r['l2_255']:>7.0f} {r['psnr']:>6.2f} {r['ssim']:>5.3f} "
            f"{r['cumulative_reward']:>6.2f}"
        )
    print(
        "outputs (s): "
        + "; ".join(
            f"{r['agent']}: " + ", ".join(f"{k} {v:.2f}" for k, v in r["outputs_s"].items()) for r in rows
        )
    )
    for r in rows:
        if "command_s" in r:
            gif = r["outputs_s"]["gif"]
            print(
                f"whole command, {r['agent']} ({r['command_workers']} process(es)): {r['command_s']:.2f} s (PSNR {r['command_psnr']:.2f} dB); "
                f"the GIF {gif:.2f} s = {100 * gif / r['command_s']:.0f} % of it"
            )
        if "command_fast_exit_s" in r:
            fast, normal = r["command_fast_exit_s"], r["command_normal_exit_s"]
            print(
                f"  fast exit: {', '.join(f'{v:.2f}' for v in fast)} s (mean {sum(fast) / len(fast):.2f}); "
                f"usual shutdown: {', '.join(f'{v:.2f}' for v in normal)} s (mean {sum(normal) / len(normal):.2f})"
            )
        for default, one in r.get("command_defaults", []):
            print(
                f"  as typed: {default['command_s']:.2f} s ({default['command_workers']} process(es), "
                f"load average {default['command_load']}, PSNR {default['command_psnr']:.2f} dB); "
                f"--threads 1: {one['command_s']:.2f} s (load average {one['command_load']})"
            )
    for r in rows:
        if r.get("cnn_reference_samples_per_s"):
            print(
                f"reference: actor + critic inference, batch 256: {r['cnn_reference_samples_per_s']:.0f} "
                "samples/s (docs/design.md, section 2 measured about 22,500/s for one network on an idle machine)"
            )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"height": args.height, "width": args.width, "rows": rows}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
