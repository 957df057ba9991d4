"""Where the windowed painters' time goes by batch size, in one run: per scale, the batch steps,
windows per step and seconds of each painter, and each agent's cost per call against its batch.

Issue 12's runtime target asks the bundled policy at its defaults (K = 8 proposals, the gain rule)
to paint in at most half the time of the greedy search in windows (k = 64) with the same strokes.
Both paint through the same :class:`~paint_rl.painter.painter.Painter`, which hands its agent one
batch of windows per step, so their time ratio is set by two things this bench measures:

* ``scales``: each image painted by both painters (as ``bench/runtime_target.py`` paints them, one
  after the other, the order alternating from image to image), and per scale: the batch steps, the
  windows per step, the strokes painted per step, the agent's seconds (its ``act``) and the
  painter's own (placing windows, drawing, the error grid: the rest of the scale's time).
* ``calls``: each agent's ``act`` on ``B`` windows for each ``B`` of ``--batches``: 41 x 41 windows
  cut at seeded positions from the first image and from the policy's painting of it after a
  quarter of its strokes (a canvas partly painted, as the painter's windows are). ``--reps``
  rounds of ``--iters`` calls, the agents alternating; the median milliseconds per call.

Images: the policy's training images (scikit-image's astronaut, coffee and rocket; never the sample,
Table 3's paintings or the benchmark sets), resized to ``--resize WxH`` (the sample's 451 x 300 by
default) and painted with ``--strokes`` (the README's 20,000), then their centre ``--crop`` squares
(400: Table 3's size) with ``--crop-strokes`` (Table 3's 1000); loaded as ``bench/stop_rule.py``
loads its images. One torch thread; ``malloc`` tuned
as the ``paint-rl`` commands tune it. Prints tables, writes JSON (``--out``).

    PYTHONPATH=. python bench/batch_sizes.py [--images astronaut,coffee,rocket] [--resize 451x300]
        [--strokes 20000] [--crop 400] [--crop-strokes 1000] [--batches 1,2,4,8,16,32]
        [--reps 5] [--iters 10] [--threads 1] [--out outputs/bench/batch_sizes.json]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import write_json  # noqa: E402

PAINTERS = ("policy", "greedy-window")


def make(name: str, seed: int = 0):
    """The agent ``name`` as ``paint-rl paint --agent NAME`` runs it (the policy: the bundled one)."""
    from paint_rl.painter.agents import DEFAULT_PROPOSALS, make_agent

    if name == "policy":
        return make_agent("policy", policy_color="optimal", proposals=DEFAULT_PROPOSALS, seed=seed)
    return make_agent(name, seed=seed)


def load_image(name: str, resize: str | None = None, crop: int | None = None) -> torch.Tensor:
    """A training image ``(3, H, W)`` in [0, 1], loaded, resized (``WxH``) or cut to its centre
    ``crop`` square as ``bench/stop_rule.py`` loads its images (:func:`stop_rule.load_images`)."""
    from stop_rule import load_images

    ((_, image),) = load_images(name, resize, crop)
    return torch.from_numpy(image).permute(2, 0, 1).float().div(255.0).contiguous()


def paint_by_scale(agent, target: torch.Tensor, strokes: int, config, seed: int = 0) -> dict:
    """Paint ``target`` with ``agent`` and return per scale its steps, windows, painted strokes and
    seconds (the agent's and the painter's own), and the painting's totals."""
    from paint_rl.painter.metrics import image_metrics
    from paint_rl.painter.painter import Painter

    painter = Painter(agent, config, seed=seed)
    scales: dict[int, dict] = {}
    current: dict = {}
    act = agent.act

    def timed_act(windows, decoder):
        t = time.perf_counter()
        action, keep = act(windows, decoder)
        current["agent"] += time.perf_counter() - t
        current["steps"] += 1
        current["windows"] += int(windows.batch_size[0])
        return action, keep

    paint_scale = painter._paint_scale

    def timed_scale(s, goal, start):
        current.clear()
        current.update(scale=s, steps=0, windows=0, agent=0.0, start_count=painter.count)
        t = time.perf_counter()
        paint_scale(s, goal, start)
        row = scales.setdefault(
            s, {"scale": s, "steps": 0, "windows": 0, "painted": 0, "agent": 0.0, "own": 0.0}
        )
        seconds = time.perf_counter() - t
        row["steps"] += current["steps"]
        row["windows"] += current["windows"]
        row["painted"] += painter.count - current["start_count"]
        row["agent"] += current["agent"]
        row["own"] += seconds - current["agent"]

    agent.act = timed_act
    painter._paint_scale = timed_scale
    try:
        result = painter.paint(target, strokes)
    finally:
        agent.act = act
    m = image_metrics(result.image, result.target, initial_loss=result.initial_loss)
    return {
        "seconds": result.seconds,
        "strokes": len(result.strokes),
        "psnr": m["psnr"],
        "cumulative_reward": m["cumulative_reward"],
        "scales": sorted(scales.values(), key=lambda r: -r["scale"]),
        "image": result.image,
    }


def windows_at(
    canvas: torch.Tensor, target: torch.Tensor, batch: int, generator: torch.Generator, window: int
):
    """``batch`` windows of ``window`` px cut at seeded positions, as the painter hands them to an agent."""
    from tensordict import TensorDict

    from paint_rl.render.media import crop_batch

    _, h, w = target.shape
    rows = torch.randint(0, h - window + 1, (batch,), generator=generator)
    cols = torch.randint(0, w - window + 1, (batch,), generator=generator)
    origins = torch.stack([rows, cols], 1)
    return TensorDict(
        {
            "canvas": crop_batch(canvas, origins, window, window),
            "target": crop_batch(target, origins, window, window),
            "position": torch.rand((batch, 2), generator=generator) * (window - 1),
            "step_count": torch.zeros((batch, 1), dtype=torch.long),
        },
        batch_size=[batch],
    )


def time_calls(agents: dict, canvas, target, batches: list[int], reps: int, iters: int, config) -> list[dict]:
    """Median milliseconds per ``act`` call of each agent at each batch size, the agents alternating."""
    decoder = config.decoder()
    generator = torch.Generator().manual_seed(0)
    rows = []
    for batch in batches:
        windows = windows_at(canvas, target, batch, generator, config.window)
        times: dict[str, list[float]] = {name: [] for name in agents}
        for rep in range(reps):
            order = list(agents) if rep % 2 == 0 else list(reversed(agents))
            for name in order:
                agent = agents[name]
                agent.act(windows, decoder)  # warm-up
                t = time.perf_counter()
                for _ in range(iters):
                    agent.act(windows, decoder)
                times[name].append((time.perf_counter() - t) / iters * 1000)
        row = {"batch": batch}
        for name in agents:
            row[f"{name}_ms"] = statistics.median(times[name])
        row["ratio"] = row["policy_ms"] / row["greedy-window_ms"]
        rows.append(row)
        print(
            f"B {batch}: policy {row['policy_ms']:.2f} ms, greedy in windows {row['greedy-window_ms']:.2f} ms",
            flush=True,
        )
    return rows


def summarise(case: str, paintings: list[dict]) -> list[dict]:
    """Per scale of ``case``, summed over its images: each painter's steps, windows and painted
    strokes per step, agent and own seconds, and the time ratio (policy / greedy)."""
    out = []
    scales = sorted({s["scale"] for p in paintings for s in p["scales"]}, reverse=True)
    for s in scales + [0]:  # 0: all scales together
        row = {"case": case, "scale": s or "all"}
        for name in PAINTERS:
            rows = [r for p in paintings if p["painter"] == name for r in p["scales"] if s in (0, r["scale"])]
            steps = sum(r["steps"] for r in rows)
            row[f"{name}/steps"] = steps
            row[f"{name}/windows_per_step"] = sum(r["windows"] for r in rows) / max(steps, 1)
            row[f"{name}/painted_per_step"] = sum(r["painted"] for r in rows) / max(steps, 1)
            row[f"{name}/agent_s"] = sum(r["agent"] for r in rows)
            row[f"{name}/own_s"] = sum(r["own"] for r in rows)
        total = {n: row[f"{n}/agent_s"] + row[f"{n}/own_s"] for n in PAINTERS}
        row["ratio"] = total["policy"] / total["greedy-window"] if total["greedy-window"] else float("nan")
        out.append(row)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", default="astronaut,coffee,rocket", help="scikit-image built-in names")
    parser.add_argument("--resize", default="451x300", help="WxH of the first case ('' to skip it)")
    parser.add_argument("--strokes", type=int, default=20_000)
    parser.add_argument("--crop", type=int, default=400, help="side of the second case (0 to skip it)")
    parser.add_argument("--crop-strokes", type=int, default=1000)
    parser.add_argument("--batches", default="1,2,4,8,16,32")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--iters", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="outputs/bench/batch_sizes.json")
    args = parser.parse_args()
    images = [n.strip() for n in args.images.split(",") if n.strip()]
    try:
        size = [int(v) for v in args.resize.lower().split("x")] if args.resize else None
        batches = [int(b) for b in args.batches.split(",") if b.strip()]
    except ValueError:
        parser.error("--resize is WxH and --batches a comma list of integers")
    if size is not None and len(size) != 2:
        parser.error("--resize is WxH")
    if not images or (size is None and not args.crop) or any(b < 1 for b in batches):
        parser.error("need images, a case (--resize or --crop) and batches >= 1")
    if args.reps < 1 or args.iters < 1:
        parser.error("--reps and --iters must be >= 1")
    torch.set_num_threads(args.threads)
    from paint_rl.cli.allocator import tune_allocator

    tune_allocator()
    from paint_rl.painter.painter import PainterConfig

    agents = {name: make(name) for name in PAINTERS}
    config = PainterConfig.for_policy(agents["policy"].options, polish=0)
    cases = []
    if size is not None:
        cases.append(("resize", args.strokes, {"resize": args.resize}))
    if args.crop:
        cases.append(("crop", args.crop_strokes, {"crop": args.crop}))
    start = time.perf_counter()
    paintings, summary = [], []
    for case, strokes, how in cases:
        done = []
        for i, image in enumerate(images):
            target = load_image(image, **how)
            for name in PAINTERS if i % 2 == 0 else reversed(PAINTERS):
                out = paint_by_scale(make(name), target, strokes, config)
                out.pop("image")
                done.append({"case": case, "image": image, "painter": name, **out})
                print(
                    f"{case} {image} {name}: {out['seconds']:.1f} s, {out['psnr']:.2f} dB, "
                    f"{sum(s['steps'] for s in out['scales'])} steps",
                    flush=True,
                )
        paintings += done
        summary += summarise(case, done)

    # the per-call costs, on a canvas partly painted by the policy
    first = load_image(images[0], **cases[0][2])
    canvas = paint_by_scale(make("policy"), first, max(1, cases[0][1] // 4), config)["image"]
    calls = time_calls(agents, canvas, first, batches, args.reps, args.iters, config)

    print(
        "\n| case | scale | policy: steps, windows / step, painted / step, agent s, own s | greedy in windows | time ratio |"
    )
    print("| --- | --- | --- | --- | ---: |")
    for r in summary:
        cells = [
            f"{r[f'{n}/steps']}, {r[f'{n}/windows_per_step']:.1f}, {r[f'{n}/painted_per_step']:.1f}, "
            f"{r[f'{n}/agent_s']:.1f}, {r[f'{n}/own_s']:.1f}"
            for n in PAINTERS
        ]
        print(f"| {r['case']} | {r['scale']} | {cells[0]} | {cells[1]} | {r['ratio']:.2f} |")
    print(
        "\n| windows B | policy ms / call | greedy in windows ms / call | ratio | policy ms / window | greedy ms / window |"
    )
    print("| ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in calls:
        b = r["batch"]
        print(
            f"| {b} | {r['policy_ms']:.2f} | {r['greedy-window_ms']:.2f} | {r['ratio']:.2f} | "
            f"{r['policy_ms'] / b:.2f} | {r['greedy-window_ms'] / b:.2f} |"
        )
    write_json(
        args.out,
        {
            "args": vars(args),
            "threads": torch.get_num_threads(),
            "seconds": time.perf_counter() - start,
            "summary": summary,
            "calls": calls,
            "paintings": paintings,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
