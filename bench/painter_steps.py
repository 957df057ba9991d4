"""Where the windowed painter's time goes, per scale: batch steps, windows per step, the share of
windows painted, and the time per step, for the bundled policy and the greedy search in windows.

A batch step of the windowed painter (``paint_rl.painter.painter``) refills the free window slots,
calls the agent once on all active windows and draws the kept strokes. Its time is taken from one
agent call to the next (the last step of a scale up to the scale's end), so it holds the refill,
the agent and the drawing. ``painted`` is the share of the windows given to the agent whose stroke
it kept (the others were retired unpainted: a step that paints fewer strokes makes more steps for
the same budget). Per scale and painter it prints the mean time of a step and of a window (all
steps' time over all their windows).

Both painters paint the same targets with the same strokes, painter config (the policy's stroke
options, as ``paint-rl table3`` uses for every agent), seed and threads, in this process, the
order alternating from round to round; the first round is a warm-up, not counted. Targets: centre
crops of ``--images`` (a folder or file; default: the training images, never a benchmark set),
``--size`` pixels, ``--strokes`` each. ``malloc`` is tuned as the commands tune it.

Prints a table per painter and scale; writes JSON (``--out``).

    PYTHONPATH=. python bench/painter_steps.py [--images DIR] [--max-images 3] [--size 400]
        [--strokes 1000] [--rounds 2] [--threads 1] [--out outputs/bench/painter_steps.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import write_json  # noqa: E402

from paint_rl.envs.data import ImageSource  # noqa: E402


class StepClock:
    """Wraps an agent: records ``(scale, windows, seconds, kept)`` for each batch step of the
    painter (``kept``: the windows whose stroke the agent kept, to be painted)."""

    def __init__(self, agent):
        self.agent = agent
        self.name = agent.name
        self.steps: list[tuple[int, int, float, int]] = []
        self.scale = None
        self._last = None  # (start time, windows, kept) of the step in progress

    def __getattr__(self, key):  # options, decline_penalty, ... of the wrapped agent
        return getattr(self.agent, key)

    def act(self, windows, decoder):
        self.close()
        start = time.perf_counter()
        action, keep = self.agent.act(windows, decoder)
        self._last = (start, int(windows.batch_size[0]), int(keep.sum()))
        return action, keep

    def close(self) -> None:
        """End the step in progress (at the next agent call or the scale's end)."""
        if self._last is not None:
            start, n, kept = self._last
            self.steps.append((self.scale, n, time.perf_counter() - start, kept))
            self._last = None


def clocked_painter():
    """A ``Painter`` whose scales tell the :class:`StepClock` agent where they start and end."""
    from paint_rl.painter.painter import Painter

    class ClockedPainter(Painter):
        def _paint_scale(self, s, goal, start):
            self.agent.close()
            self.agent.scale = s
            try:
                super()._paint_scale(s, goal, start)
            finally:
                self.agent.close()

    return ClockedPainter


def per_scale(steps: list[tuple[int, int, float, int]]) -> dict:
    """Per-scale totals and means of a painter's steps, coarse to fine."""
    out = {}
    for s in sorted({st[0] for st in steps}, reverse=True):
        rows = np.array([(n, t, k) for sc, n, t, k in steps if sc == s], dtype=float)
        n, t, kept = rows[:, 0], rows[:, 1], rows[:, 2]
        out[int(s)] = {
            "steps": len(rows),
            "windows_per_step": float(n.mean()),
            "kept_share": float(kept.sum() / n.sum()),
            "seconds": float(t.sum()),
            "step_ms": float(t.mean()) * 1e3,
            "window_ms": float(t.sum() / n.sum()) * 1e3,
        }
    return out


def load_targets(spec: str | None, max_images: int, size: int) -> list[tuple[str, torch.Tensor]]:
    """Centre crops ``(3, size, size)`` in [0, 1] of the first ``max_images`` images of ``spec``
    (default: the training images), through ``bench/stop_rule.py``'s loader."""
    from stop_rule import load_images

    if spec is None:
        spec = ",".join(ImageSource.builtin().split()[0].names[:max_images])
    images = load_images(spec, None, size)[:max_images]
    return [(name, torch.from_numpy(image).permute(2, 0, 1).float() / 255) for name, image in images]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", default=None, help="folder or file (default: the training images)")
    parser.add_argument("--max-images", type=int, default=3)
    parser.add_argument("--size", type=int, default=400, help="centre crops of this side")
    parser.add_argument("--strokes", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=2, help="counted rounds after a warm-up round")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="outputs/bench/painter_steps.json")
    args = parser.parse_args()
    if args.rounds < 1 or args.max_images < 1 or args.strokes < 1:
        parser.error("--rounds, --max-images and --strokes must be >= 1")
    torch.set_num_threads(args.threads)
    from paint_rl.cli.allocator import tune_allocator

    tuned = tune_allocator()
    from runtime_target import painters

    from paint_rl.painter.agents import PolicyAgent
    from paint_rl.painter.metrics import image_metrics
    from paint_rl.painter.painter import PainterConfig

    config = PainterConfig.for_policy(PolicyAgent.from_checkpoint().options, polish=0)
    makers = painters()  # the bundled policy as paint-rl paint runs it, and the greedy search in windows
    targets = load_targets(args.images, args.max_images, args.size)
    painter_cls = clocked_painter()
    steps = {name: [] for name in makers}
    quality = {name: [] for name in makers}
    for rnd in range(args.rounds + 1):
        order = list(makers) if rnd % 2 == 0 else list(makers)[::-1]
        for name in order:
            for _, target in targets:
                agent = StepClock(makers[name](args.seed))
                result = painter_cls(agent, config, seed=args.seed).paint(target, args.strokes)
                if rnd == 0:
                    continue  # warm-up
                steps[name].extend(agent.steps)
                m = image_metrics(result.image, result.target, initial_loss=result.initial_loss)
                quality[name].append(m["cumulative_reward"])
        print(f"round {rnd}/{args.rounds}{' (warm-up)' if rnd == 0 else ''} done", flush=True)

    report = {name: per_scale(st) for name, st in steps.items()}
    print("\n| painter | scale | steps | windows / step | painted | ms / step | ms / window | seconds |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, scales in report.items():
        for s, r in scales.items():
            print(
                f"| {name} | {s} | {r['steps']} | {r['windows_per_step']:.1f} | {r['kept_share']:.2f} | "
                f"{r['step_ms']:.2f} | {r['window_ms']:.3f} | {r['seconds']:.2f} |"
            )
    totals = {name: sum(r["seconds"] for r in scales.values()) for name, scales in report.items()}
    ratio = totals["policy"] / totals["greedy-window"]
    print(
        f"\ntotal seconds: policy {totals['policy']:.2f}, greedy in windows {totals['greedy-window']:.2f}, "
        f"ratio {ratio:.3f}; mean cumulative reward {np.mean(quality['policy']):.3f} % against "
        f"{np.mean(quality['greedy-window']):.3f} %"
    )
    write_json(
        args.out,
        {
            "threads": args.threads,
            "malloc_tuned": tuned,
            "images": args.images,
            "targets": [name for name, _ in targets],
            "size": args.size,
            "strokes": args.strokes,
            "rounds": args.rounds,
            "scales": report,
            "totals": totals,
            "ratio": ratio,
            "cumulative_reward": {name: float(np.mean(q)) for name, q in quality.items()},
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
