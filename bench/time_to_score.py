"""Time to score: training wall clock until Benchmark 2 reaches a threshold, paint_rl against SB3 PPO.

Two learners, one after the other in the same invocation (``--learners``, default paint_rl first),
on the same CPU with the same torch thread count (``--threads``):

* **paint_rl**: ``algo=search`` (search-improved cloning, ``docs/search.md``) from scratch, composed
  by Hydra from ``paint_rl/conf`` like ``train.py`` (``--override KEY=VALUE`` adds overrides) and
  run by the scheme itself (:data:`paint_rl.train.run.SCHEMES`) with its defaults: 128 canvases,
  2048 frames per iteration, 16 + 16 candidates per state, 16 Adam steps per iteration
  (``--override algo=ppo`` etc. times another scheme instead).
* **SB3**: Stable-Baselines3 ``PPO`` with the paper's setup: 16 copies of the Gymnasium env
  ``paint_rl/Paint-v0`` in a ``DummyVecEnv`` and the paper's CNN (``bench/sb3_paint.py``, as in
  ``bench/train_throughput.py``), 2048 frames per update; by default the schedule of paint_rl's
  PPO (3 epochs of minibatches of 512, lr 3e-4; ``--sb3-epochs``, ``--sb3-batch-size``). Its env
  is built from the same composed ``env`` config as paint_rl's training env (``env.*`` overrides
  apply to both).

Score: Benchmark 2 (blank start) on ``--n`` held-out patches (``make_benchmark(2, n, seed 1234)``
from the held-out built-in images), scored by :func:`paint_rl.envs.benchmarks.evaluate` as
``paint-rl evaluate`` does (critic condition on, t_min 5, at most 50 strokes, deterministic
policy). Both learners are scored on the same patches through the same TorchRL env; the SB3
model acts through :class:`sb3_paint.SB3Policy` (``predict(deterministic=True)`` on the same
observation). For paint_rl the learned search with ``--proposals K`` (default 8, the evaluate
CLI's ``proposal_policy``) is scored too; the headline is the deterministic policy (K = 1): at
K = 8 the exact scoring of the proposals does most of the work even for a barely trained policy.

Clock: each learner's clock counts training only (env steps, search, updates). After each
training iteration (2048 frames for both), once ``--eval-every`` seconds of training have passed
since the last evaluation, the learner is evaluated (evaluation time is not counted, but
reported); it stops when its K = 1 score reaches ``--threshold`` or its training time reaches
``--budget-minutes``. The time to threshold is the training time at the first evaluation at or
above the threshold (so it is resolved to one evaluation interval); a learner that never reaches
it counts as the budget ("not reached"). Setup (building envs and networks) is not counted either.

Prints a table and the ratio SB3 time / paint_rl time, and writes every evaluation point to JSON.

Usage::

    PYTHONPATH=. python bench/time_to_score.py --out outputs/bench/time_to_score.json
    PYTHONPATH=. python bench/time_to_score.py --budget-minutes 1 --eval-every 20 --threshold 5   # smoke
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

log = logging.getLogger("time_to_score")

FRAMES_PER_UPDATE = 2048
SB3_ENVS = 16
EVAL_MAX_STEPS = 50
EVAL_T_MIN = 5
LEARNERS = ("paint_rl", "sb3")


# ---------------------------------------------------------------------------- bookkeeping


class ScoreClock:
    """One learner's training clock: evaluates when due, stops at the threshold or the budget.

    Call :meth:`start` when training starts and :meth:`tick` after every training iteration;
    ``evaluate()`` returns a dict with at least ``"score"`` (the headline, compared with the
    threshold). Time spent in ``evaluate`` is kept out of the training time.
    """

    def __init__(
        self,
        name: str,
        *,
        threshold: float,
        budget_s: float,
        every_s: float,
        evaluate: Callable[[], dict[str, float]] | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ):
        if budget_s <= 0 or every_s <= 0:
            raise ValueError(f"budget and evaluation interval must be > 0 s, got {budget_s}, {every_s}")
        self.name = name
        self.threshold = float(threshold)
        self.budget_s = float(budget_s)
        self.every_s = float(every_s)
        self.evaluate = evaluate
        self.clock = clock
        self.points: list[dict[str, float]] = []
        self.eval_seconds = 0.0
        self.reached_at: float | None = None
        self.frames = 0
        self._start: float | None = None
        self._next_eval = self.every_s

    def start(self, *, evaluate_first: bool = False) -> None:
        self._start = self.clock()
        if evaluate_first:
            self._evaluate(0, 0.0)

    def training_seconds(self) -> float:
        if self._start is None:
            raise RuntimeError("ScoreClock.start() was not called")
        return self.clock() - self._start - self.eval_seconds

    @property
    def reached(self) -> bool:
        return self.reached_at is not None

    def tick(self, frames: int) -> bool:
        """After a training iteration at ``frames`` frames: evaluate if due; ``True``: stop training."""
        self.frames = int(frames)
        t = self.training_seconds()
        over = t >= self.budget_s
        if t >= self._next_eval or over:
            self._evaluate(frames, t)
        return self.reached or over

    def finish(self, frames: int) -> None:
        """Evaluate once more if training ended (for another reason) after the last evaluation."""
        self.frames = int(frames)
        if not self.points or self.points[-1]["frames"] != frames:
            self._evaluate(frames, self.training_seconds())

    def _evaluate(self, frames: int, t: float) -> None:
        t0 = self.clock()
        scores = self.evaluate()
        took = self.clock() - t0
        self.eval_seconds += took
        point = {"seconds": t, "frames": int(frames), "eval_seconds": took, **scores}
        self.points.append(point)
        if self.reached_at is None and scores["score"] >= self.threshold:
            self.reached_at = t
        self._next_eval = (math.floor(t / self.every_s) + 1) * self.every_s
        extra = "".join(f", {k} {v:.2f}" for k, v in scores.items() if k.endswith("/score"))
        log.info(
            "%s: %.0f s of training, %d frames: B2 %.2f %%%s (evaluation %.1f s)%s",
            self.name,
            t,
            frames,
            scores["score"],
            extra,
            took,
            " -> threshold reached" if self.reached_at == t else "",
        )

    def summary(self) -> dict[str, Any]:
        """The row of the report: time to threshold (or the budget), final score, frames, evaluations."""
        last = self.points[-1] if self.points else {}
        return {
            "learner": self.name,
            "reached": self.reached,
            "time_to_threshold_s": self.reached_at,
            "counted_s": self.reached_at if self.reached else self.budget_s,
            "frames_at_threshold": first_crossing(self.points, "score", self.threshold, "frames"),
            "final_score": last.get("score"),
            "best_score": max((p["score"] for p in self.points), default=None),
            "frames": self.frames,
            "training_seconds": last.get("seconds"),
            "evaluations": len(self.points),
            "eval_seconds": self.eval_seconds,
        }


def first_crossing(points: list[dict], key: str, threshold: float, field: str = "seconds"):
    """``field`` of the first point whose ``key`` is at least ``threshold`` (``None``: never)."""
    for p in points:
        if key in p and p[key] >= threshold:
            return p[field]
    return None


def time_ratio(sb3: dict, ours: dict) -> tuple[float | None, str]:
    """SB3 time / paint_rl time from two :meth:`ScoreClock.summary` rows, with what it is.

    Returns ``(value, relation)``: ``"="`` both reached; ``">="`` only paint_rl reached (SB3's time
    is at least the budget); ``"<="`` only SB3 reached; ``(None, "")`` neither did.
    """
    if sb3["reached"] and ours["reached"]:
        relation = "="
    elif ours["reached"]:
        relation = ">="
    elif sb3["reached"]:
        relation = "<="
    else:
        return None, ""
    return sb3["counted_s"] / max(ours["counted_s"], 1e-9), relation


def proposals_summary(clock: ScoreClock, k: int, scheme: str) -> dict[str, Any]:
    """The summary row of paint_rl's learned search (``k{k}/score`` of the points) on the K = 1 run."""
    key = f"k{k}/score"
    at = first_crossing(clock.points, key, clock.threshold)
    scores = [p[key] for p in clock.points if key in p]
    return {
        **clock.summary(),
        "learner": f"{clock.name}_k{k}",
        "label": f"paint_rl algo={scheme}, learned search (K={k})",
        "reached": at is not None,
        "time_to_threshold_s": at,
        "counted_s": at if at is not None else clock.budget_s,
        "frames_at_threshold": first_crossing(clock.points, key, clock.threshold, "frames"),
        "final_score": scores[-1] if scores else None,
        "best_score": max(scores, default=None),
    }


def time_cell(row: dict) -> str:
    if row["reached"]:
        return f"{row['time_to_threshold_s']:.0f} s"
    return f">= {row['counted_s']:.0f} s (not reached)"


def ratio_text(value: float | None, relation: str) -> str:
    if value is None:
        return "undetermined (neither reached the threshold)"
    return f"{'' if relation == '=' else relation + ' '}{value:.2f}x"


# ---------------------------------------------------------------------------- learners


def compose_config(overrides: list[str]):
    """``paint_rl/conf/config.yaml`` composed with ``overrides``, as ``train.py`` composes it."""
    from hydra import compose, initialize_config_dir

    from paint_rl.train.config import CONFIG_DIR, register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("config", overrides=overrides)


def paint_rl_overrides(args) -> list[str]:
    """``algo=search`` (unless ``--override algo=...`` picks another scheme) and the bench's settings."""
    scheme = [] if any(o.startswith("algo=") for o in args.override) else ["algo=search"]
    return [
        *scheme,
        f"out_dir={Path(args.work_dir) / 'paint_rl'}",
        f"seed={args.seed}",
        f"threads={args.threads}",
        "algo.total_frames=1000000000",  # the bench's clock stops the run, not the frame budget
        "algo.max_minutes=null",
        "eval.every=0",  # the bench evaluates on its own clock
        "eval.at_start=false",
        "checkpoint_every=0",
        "logger=none",
        "logger.progress_bar=false",
        *args.override,
    ]


def score_patches(cfg, patches: str, n: int, seed: int):
    """The blank-start set the learners are scored on: Benchmark 2's held-out patches
    (``"benchmark"``), or patches cut the same way from the training images (``"validation"``,
    as ``algo.select_best`` does), to compare settings without looking at the benchmark."""
    from paint_rl.envs.benchmarks import make_benchmark
    from paint_rl.envs.data import ImageSource

    source = None
    if patches == "validation":
        source = ImageSource.training(str(cfg.env.references))
    elif patches != "benchmark":
        raise ValueError(f"patches: expected 'benchmark' or 'validation', got {patches!r}")
    return make_benchmark(2, n, seed, source, patch_size=int(cfg.env.canvas_size))


def scorer(cfg, bench) -> Callable[..., dict[str, float]]:
    """``score(policy)``: :func:`evaluate` of ``policy`` on ``bench`` with ``paint-rl evaluate``'s rules."""
    from paint_rl.envs.benchmarks import evaluate
    from paint_rl.train.builders import env_stroke_kwargs

    kwargs = dict(
        max_steps=EVAL_MAX_STEPS,
        t_min=EVAL_T_MIN,
        report_steps=(10, 20),
        layout=str(cfg.env.layout),
        obs_size=int(cfg.env.obs_size),
        device=str(cfg.device),
        env_kwargs=env_stroke_kwargs(cfg.env),
    )
    return lambda policy: evaluate(policy, bench, **kwargs)


def train_paint_rl(cfg, clock: ScoreClock, bench, args) -> dict[str, Any]:
    """``algo=search`` from scratch through its scheme, stopped by ``clock``."""
    from paint_rl.learn.search_bc import proposal_policy
    from paint_rl.train.builders import env_stroke_kwargs
    from paint_rl.train.run import SCHEMES
    from paint_rl.train.session import Run
    from paint_rl.train.validation import validate

    validate(cfg)
    if cfg.algo.get("init"):
        raise ValueError("this bench trains from scratch: drop algo.init")

    class TimedRun(Run):
        def on_iteration(self, state, metrics):  # after each iteration of a phase
            if clock.tick(state.frames):
                state.deadline = time.monotonic() - 1.0  # every phase stops at its deadline

    t0 = time.perf_counter()
    r = TimedRun(cfg)
    score = scorer(cfg, bench)
    k = int(args.proposals)

    def evaluate() -> dict[str, float]:
        out = score(r.state.actor)
        if k > 1:
            searched = proposal_policy(
                r.state.actor,
                k,
                canvas_size=int(cfg.env.canvas_size),
                env_kwargs=env_stroke_kwargs(cfg.env),
                layout=str(cfg.env.layout),
                size=int(cfg.env.obs_size),
                seed=args.bench_seed,
                device=str(cfg.device),
            )
            t = time.perf_counter()
            out.update({f"k{k}/{key}": v for key, v in score(searched).items()})
            out[f"k{k}/eval_seconds"] = time.perf_counter() - t
        return out

    clock.evaluate = evaluate
    setup = time.perf_counter() - t0
    log.info("paint_rl: algo=%s from scratch, set up in %.1f s", cfg.algo.name, setup)
    clock.start(evaluate_first=args.eval_at_start)
    SCHEMES[str(cfg.algo.name)](r)
    clock.finish(r.state.frames)
    return {"setup_seconds": setup, "checkpoint": str(r.checkpoint_path), "iterations": r.state.iteration}


def gym_env_kwargs(cfg) -> dict[str, Any]:
    """``gymnasium.make("paint_rl/Paint-v0", **kwargs)`` arguments of the composed ``cfg.env``."""
    from omegaconf import OmegaConf

    e = OmegaConf.to_container(cfg.env, resolve=True)
    for key in ("name", "num_envs", "compile"):
        e.pop(key, None)
    e["width_range"] = tuple(e["width_range"])
    e["seed"] = int(cfg.seed)  # the patch bank's seed, as in paint_rl's training env
    e["device"] = str(cfg.device)
    return e


def train_sb3(cfg, clock: ScoreClock, bench, args) -> dict[str, Any]:
    """SB3 PPO (16 Gymnasium envs, the paper's CNN), one 2048-frame update per call, stopped by ``clock``."""
    from sb3_paint import SB3Policy, make_ppo, make_vec_env

    t0 = time.perf_counter()
    torch.manual_seed(args.seed)
    vec = make_vec_env(SB3_ENVS, gym_env_kwargs(cfg))
    model = make_ppo(
        vec,
        n_steps=FRAMES_PER_UPDATE // SB3_ENVS,
        epochs=args.sb3_epochs,
        batch_size=args.sb3_batch_size,
        seed=args.seed,
        learning_rate=args.sb3_lr,
    )
    score = scorer(cfg, bench)
    clock.evaluate = lambda: score(SB3Policy(model))
    setup = time.perf_counter() - t0
    log.info(
        "sb3: PPO, %d envs, %d epochs of minibatches of %d, set up in %.1f s",
        SB3_ENVS,
        args.sb3_epochs,
        args.sb3_batch_size,
        setup,
    )
    clock.start(evaluate_first=args.eval_at_start)
    while True:
        model.learn(total_timesteps=FRAMES_PER_UPDATE, reset_num_timesteps=False)
        if clock.tick(model.num_timesteps):
            break
    path = Path(args.work_dir) / "sb3_ppo.zip"
    model.save(path)
    vec.close()
    return {"setup_seconds": setup, "checkpoint": str(path)}


# ---------------------------------------------------------------------------- report


def print_table(rows: list[dict], args) -> None:
    print(
        f"\nBenchmark 2 ({args.n} patches) >= {args.threshold:g} %, budget {args.budget_minutes:g} min "
        f"of training, {args.threads} torch thread(s), learners one after the other"
    )
    head = f"{'learner':44s} {'time to threshold':>26s} {'final B2':>9s} {'frames':>9s} {'evals':>6s} {'eval s':>7s}"
    print(head)
    print("-" * len(head))
    for row in rows:
        final = "-" if row["final_score"] is None else f"{row['final_score']:.2f}"
        print(
            f"{row['label']:44s} {time_cell(row):>26s} {final:>9s} {row['frames']:9d} "
            f"{row['evaluations']:6d} {row['eval_seconds']:7.1f}"
        )


def sb3_version() -> str | None:
    try:
        from importlib.metadata import version

        return version("stable-baselines3")
    except Exception:  # not installed
        return None


def git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parent,
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip()


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--threshold", type=float, default=80.0, help="Benchmark 2 score to reach, %% (default 80)"
    )
    p.add_argument(
        "--budget-minutes", type=float, default=20.0, help="training budget per learner (default 20)"
    )
    p.add_argument(
        "--eval-every", type=float, default=60.0, help="seconds of training between evaluations (default 60)"
    )
    p.add_argument("--n", type=int, default=200, help="Benchmark 2 patches (default 200)")
    p.add_argument("--bench-seed", type=int, default=1234, help="seed of the benchmark set (default 1234)")
    p.add_argument(
        "--patches",
        choices=("benchmark", "validation"),
        default="benchmark",
        help="score on Benchmark 2's held-out patches (default) or on blank-start patches of the "
        "training images (to compare settings without looking at the benchmark)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of both learners (default 0)")
    p.add_argument("--threads", type=int, default=1, help="torch threads, both learners (default 1)")
    p.add_argument(
        "--learners",
        default="paint_rl,sb3",
        help="which learners, in the order they run (default paint_rl,sb3)",
    )
    p.add_argument(
        "--proposals",
        type=int,
        default=8,
        help="paint_rl: also score learned search with K proposals at each evaluation (1: only K = 1)",
    )
    p.add_argument("--eval-at-start", action="store_true", help="also evaluate the untrained learners")
    p.add_argument("--sb3-epochs", type=int, default=3, help="SB3 PPO epochs per update (default 3)")
    p.add_argument("--sb3-batch-size", type=int, default=512, help="SB3 PPO minibatch (default 512)")
    p.add_argument("--sb3-lr", type=float, default=3e-4, help="SB3 PPO learning rate (default 3e-4)")
    p.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra Hydra override of paint_rl's config (repeatable); env.* also shapes SB3's env",
    )
    p.add_argument(
        "--work-dir", default="outputs/bench/time_to_score_run", help="checkpoints of both learners"
    )
    p.add_argument("--out", default="outputs/bench/time_to_score.json")
    args = p.parse_args(argv)
    args.learners = [x.strip() for x in args.learners.split(",") if x.strip()]
    bad = [x for x in args.learners if x not in LEARNERS]
    if bad or not args.learners:
        p.error(f"--learners: unknown {bad} (known: {', '.join(LEARNERS)})")
    if not (args.budget_minutes > 0 and args.eval_every > 0):
        p.error("--budget-minutes and --eval-every must be > 0")
    if args.n < 1 or args.threads < 1 or args.proposals < 1:
        p.error("--n, --threads and --proposals must be >= 1")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if "sb3" in args.learners and importlib.util.find_spec("stable_baselines3") is None:
        from sb3_paint import SB3_HINT

        print(
            f"error: stable-baselines3 is not installed; {SB3_HINT}, or run only paint_rl with --learners paint_rl",
            file=sys.stderr,
        )
        return 2
    torch.set_num_threads(args.threads)
    cfg = compose_config(paint_rl_overrides(args))
    bench = score_patches(cfg, args.patches, args.n, args.bench_seed)
    load_start = os.getloadavg()
    Path(args.work_dir).mkdir(parents=True, exist_ok=True)
    trainers = {"paint_rl": train_paint_rl, "sb3": train_sb3}
    labels = {
        "paint_rl": f"paint_rl algo={cfg.algo.name}, deterministic (K=1)",
        "sb3": f"SB3 PPO ({SB3_ENVS} envs, paper CNN)",
    }
    clocks, runs = {}, {}
    wall0 = time.perf_counter()
    for name in args.learners:
        clock = ScoreClock(
            name, threshold=args.threshold, budget_s=60.0 * args.budget_minutes, every_s=args.eval_every
        )
        log.info("%s: training up to %.1f min to B2 >= %g %%", name, args.budget_minutes, args.threshold)
        t0 = time.perf_counter()
        runs[name] = trainers[name](cfg, clock, bench, args)
        runs[name]["wall_seconds"] = time.perf_counter() - t0
        clocks[name] = clock

    rows, learners = [], {}
    for name, clock in clocks.items():
        row = {**clock.summary(), "label": labels[name]}
        rows.append(row)
        learners[name] = {"summary": row, **runs[name], "points": clock.points}
    searched = None
    if "paint_rl" in clocks and args.proposals > 1:
        searched = proposals_summary(clocks["paint_rl"], args.proposals, str(cfg.algo.name))
        learners["paint_rl"][f"summary_k{args.proposals}"] = searched
        rows.insert(args.learners.index("paint_rl") + 1, searched)
    print_table(rows, args)
    ratios = {}
    if "paint_rl" in clocks and "sb3" in clocks:
        ours = {"k1": (learners["paint_rl"]["summary"], "the headline: paint_rl's deterministic policy")}
        if searched is not None:
            ours[f"k{args.proposals}"] = (searched, "paint_rl with learned search")
        for key, (row, what) in ours.items():
            value, relation = time_ratio(learners["sb3"]["summary"], row)
            ratios[key] = {"value": value, "relation": relation or None}
            print(f"SB3 time / paint_rl time, {key.upper()} ({what}): {ratio_text(value, relation)}")
    report = {
        "threshold": args.threshold,
        "budget_minutes": args.budget_minutes,
        "eval_every_s": args.eval_every,
        "benchmark": {
            "kind": 2,
            "patches": args.patches,
            "n": args.n,
            "seed": args.bench_seed,
            "max_steps": EVAL_MAX_STEPS,
            "t_min": EVAL_T_MIN,
        },
        "seed": args.seed,
        "threads": args.threads,
        "order": "sequential: " + " then ".join(args.learners),
        "headline": "paint_rl deterministic policy (K=1)",
        "paint_rl_scheme": str(cfg.algo.name),
        "proposals": args.proposals,
        "overrides": paint_rl_overrides(args),
        "sb3": {
            "envs": SB3_ENVS,
            "n_steps": FRAMES_PER_UPDATE // SB3_ENVS,
            "epochs": args.sb3_epochs,
            "batch_size": args.sb3_batch_size,
            "lr": args.sb3_lr,
        },
        "wall_seconds": time.perf_counter() - wall0,
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "torch": torch.__version__,
            "stable_baselines3": sb3_version(),
            "load_average_start": load_start,
            "load_average_end": os.getloadavg(),
        },
        "commit": git_commit(),
        "ratio_sb3_over_paint_rl": ratios,
        "learners": learners,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    log.info("wrote %s (%.0f s wall in all)", out, report["wall_seconds"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
