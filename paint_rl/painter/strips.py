"""The whole-image greedy search on several CPU cores: one process per strip of the image.

The image is cut across its longer side into ``workers`` strips of equal size. Each strip is
painted by its own forked process running :class:`~paint_rl.painter.stroke_search.StrokeSearch`
(one torch thread each), with a share of the stroke budget in proportion to the strip's starting
squared error. No stroke paints across a seam between two strips (its bounding box stays inside
its strip), and every stroke is drawn in the whole image's pixel coordinates, so strokes of
different strips never touch the same pixel: the stroke lists, merged with each strip's batches
in its own order, reproduce the painting exactly (``docs/painting.md``, "Both cores").

Forking keeps the start-up cheap (the children share the parent's imported torch); processes
beat two torch threads here because most of the search's tensors are small (one thread per
operation barely gains from a second one), ``bench/paint_speed.py --workers``.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import signal
import time
import traceback

import torch
from torch import Tensor

from paint_rl.painter.stroke_search import StrokeSearch
from paint_rl.render.media import TensorMedium

log = logging.getLogger(__name__)

__all__ = ["MIN_STRIP", "paint_strips", "strips_for"]

#: a strip's short side is at least this many pixels (smaller images are painted in one process)
MIN_STRIP = 192

#: half the width of the band around each seam that is painted once the strips are done
SEAM_HALF = 8


def strips_for(height: int, width: int, workers: int) -> list[tuple[int, int, int, int]]:
    """``(r0, r1, c0, c1)`` of up to ``workers`` strips across the longer side, each with a short
    side of at least :data:`MIN_STRIP` pixels (one strip, the whole image, when none fits)."""
    along_rows = height > width
    length, other = (height, width) if along_rows else (width, height)
    n = max(1, min(int(workers), length // MIN_STRIP))
    if other < MIN_STRIP:
        n = 1
    cuts = [round(i * length / n) for i in range(n + 1)]
    if along_rows:
        return [(a, b, 0, width) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    return [(0, height, a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def _budgets(errors: list[float], strokes: int) -> list[int]:
    """``strokes`` split in proportion to ``errors`` (integers summing to ``strokes``)."""
    total = sum(errors)
    shares = [e / total if total > 0 else 1 / len(errors) for e in errors]
    out = [math.floor(strokes * s) for s in shares]
    for i in sorted(range(len(out)), key=lambda i: strokes * shares[i] - out[i], reverse=True):
        if sum(out) >= strokes:
            break
        out[i] += 1
    return out


def _paint_one(
    search: StrokeSearch,
    target,
    canvas,
    budget,
    effort,
    offset,
    seams,
    stop_loss,
    brush,
    counter,
    start,
    should_stop=None,
):
    """Paint one strip (``target`` and ``canvas`` its crops) until its budget, or until
    ``should_stop()``; returns ``(info, canvas, parts, history)`` with times counted from
    ``start`` (``time.perf_counter``)."""
    medium = TensorMedium(*canvas.shape[1:], brush=brush)
    medium.canvas.copy_(canvas)
    parts, history = [], []
    state = {"count": 0, "last": 0}

    def on_step(p0, p1, width, color, size):
        parts.append(
            (time.perf_counter() - start, p0.numpy(), p1.numpy(), width.numpy(), color.numpy(), search.q)
        )
        state["count"] += p0.shape[0]
        if counter is not None:
            counter.value = state["count"]
        if state["count"] - state["last"] >= 250:
            state["last"] = state["count"]
            history.append((time.perf_counter() - start, state["count"], search.loss()))

    info = search.paint(
        target,
        medium,
        budget,
        on_step=on_step,
        stop_loss=stop_loss,
        offset=offset,
        seams=seams,
        effort=effort,
        should_stop=should_stop,
    )
    history.append((time.perf_counter() - start, state["count"], search.loss()))
    return info, medium.canvas.numpy(), parts, history


def _child(conn, stop, *args):
    """One strip, in a forked process: paint, then send the canvas, the strokes and the history.
    Ctrl-C is the parent's to handle: the strip ends early once ``stop`` (an event) is set, and
    the parent ends the process if it is interrupted itself."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        torch.set_num_threads(1)
        conn.send(("ok", *_paint_one(*args, should_stop=stop.is_set)))
    except BaseException:  # anything, Ctrl-C included: the parent reports it
        conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


def seam_bands(strips: list[tuple[int, int, int, int]], height: int, width: int, half: int = SEAM_HALF):
    """The bands ``(r0, r1, c0, c1)`` of ``2 * half`` pixels centred on the seams between strips."""
    bands = []
    for (_, r1, _, c1), nxt in zip(strips[:-1], strips[1:], strict=True):
        if c1 == nxt[2]:  # side by side: a vertical seam at column c1
            bands.append((0, height, max(0, c1 - half), min(width, c1 + half)))
        else:  # one above the other: a horizontal seam at row r1
            bands.append((max(0, r1 - half), min(height, r1 + half), 0, width))
    return bands


def paint_strips(
    search: StrokeSearch,
    target: Tensor,
    medium: TensorMedium,
    strokes: int,
    strips: list[tuple[int, int, int, int]],
    *,
    stop_loss: float = 0.0,
    on_progress=None,
    start: float | None = None,
    should_stop=None,
) -> tuple[list[tuple], list[tuple[float, int, float]], dict]:
    """Paint ``target`` on ``medium`` (a CPU :class:`TensorMedium`, painted in place) with
    ``strokes`` strokes: one forked process per strip of ``strips``, then, in this process, a band
    around each seam (:func:`seam_bands`; its strokes may cross the seam, and no longer its own
    edges), which gets the band's share of the image area of the budget.

    Returns ``(parts, history, info)``: the batches of strokes as ``(seconds, p0, p1, width,
    color, q)`` in an order that reproduces the painting (each strip's in its own order,
    interleaved by each strip's progress, the same from run to run, then the bands'), the merged
    history ``(seconds, strokes, loss)`` and the summed search info. ``on_progress(strokes)`` is
    called while the strips are painted.
    Seconds count from ``start`` (a ``time.perf_counter()`` value; default: now). Once
    ``should_stop()`` (asked while the strips are painted, and by the bands' searches) is true, every
    strip ends after its current step and the bands are not painted: the strokes so far are returned.

    Raises:
        RuntimeError: a strip's process failed (its traceback is in the message) or died.
    """
    ctx = mp.get_context("fork")
    h, w = target.shape[1:]
    canvas = medium.canvas
    start = time.perf_counter() if start is None else start

    def sse(r0, r1, c0, c1):
        return float((canvas[:, r0:r1, c0:c1] - target[:, r0:r1, c0:c1]).square().sum())

    bands = seam_bands(strips, h, w)
    band_budgets = [round(strokes * (r1 - r0) * (c1 - c0) / (h * w)) for r0, r1, c0, c1 in bands]
    errors = [sse(*strip) for strip in strips]
    budgets = _budgets(errors, strokes - sum(band_budgets))
    jobs = []
    stop = ctx.Event()
    try:
        for i, ((r0, r1, c0, c1), budget) in enumerate(zip(strips, budgets, strict=True)):
            counter = ctx.Value("q", 0, lock=False)
            receive, send = ctx.Pipe(duplex=False)
            args = (
                send,
                stop,
                StrokeSearch(search.config, alpha=search.alpha, seed=search.seed + i),
                target[:, r0:r1, c0:c1].contiguous(),
                canvas[:, r0:r1, c0:c1].contiguous(),
                budget,
                strokes,  # the effort follows the whole budget: each stroke costs what it would in one process
                (r0, c0),
                (r0 > 0, r1 < h, c0 > 0, c1 < w),
                stop_loss,
                medium.brush,
                counter,
                start,
            )
            process = ctx.Process(target=_child, args=args, daemon=True, name=f"paint_rl-strip-{i}")
            process.start()
            send.close()
            jobs.append((process, receive, counter))
        log.debug(
            "painting %d strips with budgets %s, then seams with %s", len(strips), budgets, band_budgets
        )
        results = [None] * len(jobs)
        while any(r is None for r in results):
            if should_stop is not None and not stop.is_set() and should_stop():
                stop.set()  # each strip ends after its step and sends what it painted
            for i, (process, receive, _) in enumerate(jobs):
                if results[i] is None and receive.poll(0.05):
                    try:
                        results[i] = receive.recv()
                    except EOFError:
                        raise RuntimeError(
                            f"the painter of strip {i} died (exit code {process.exitcode})"
                        ) from None
            if on_progress is not None:
                on_progress(sum(int(c.value) for _, _, c in jobs))
    finally:
        for process, receive, _ in jobs:
            receive.close()
            if process.is_alive():
                process.terminate()
            process.join()
    for i, res in enumerate(results):
        if res[0] != "ok":
            raise RuntimeError(f"the painter of strip {i} failed:\n{res[1]}")
    parts, events = [], []
    info = {"strokes": 0, "steps": 0, "size": 0.0}
    latest = {i: (0, e) for i, e in enumerate(errors)}

    def collect(i, region, strip_info, strip_canvas, strip_parts, strip_history):
        r0, r1, c0, c1 = region
        canvas[:, r0:r1, c0:c1] = torch.from_numpy(strip_canvas)
        # each batch at its share of its strip's batches (the k-th of n at k / n): the strips'
        # batches interleave as they were painted, in an order that does not depend on timing
        parts.extend(((k + 1) / len(strip_parts), i, part) for k, part in enumerate(strip_parts))
        area = 3 * (r1 - r0) * (c1 - c0)
        events.extend((sec, i, count, loss * area) for sec, count, loss in strip_history)
        info["strokes"] += strip_info["strokes"]
        info["steps"] = max(info["steps"], strip_info["steps"])
        info["size"] = max(info["size"], strip_info["size"])

    for i, (region, res) in enumerate(zip(strips, results, strict=True)):
        collect(i, region, *res[1:])
    for j, ((r0, r1, c0, c1), budget) in enumerate(zip(bands, band_budgets, strict=True)):
        i = len(strips) + j
        latest[i] = (0, 0.0)  # a band's error is counted in the strips' until it is painted
        band_search = StrokeSearch(search.config, alpha=search.alpha, seed=search.seed + i)
        seams = (r0 > 0, r1 < h, c0 > 0, c1 < w)
        before = sse(r0, r1, c0, c1)
        res = _paint_one(
            band_search,
            target[:, r0:r1, c0:c1].contiguous(),
            canvas[:, r0:r1, c0:c1].contiguous(),
            budget,
            strokes,
            (r0, c0),
            seams,
            stop_loss,
            medium.brush,
            None,
            start,
            should_stop=should_stop,
        )
        # the band's history counts only what it lowered the error by
        area = 3 * (r1 - r0) * (c1 - c0)
        res[3][:] = [(sec, count, (loss * area - before) / area) for sec, count, loss in res[3]]
        collect(i, (r0, r1, c0, c1), *res)
        if on_progress is not None:
            on_progress(info["strokes"])
    # the strips' batches interleaved, each strip's in its order; then the bands', one after another
    parts.sort(key=lambda p: (p[1] >= len(strips), p[1] if p[1] >= len(strips) else 0, p[0], p[1]))
    # the merged history: at each report, the sums over strips of their latest counts and errors
    history = []
    for sec, i, count, err in sorted(events):
        latest[i] = (count, err)
        total = sum(e for _, e in latest.values())
        history.append((sec, sum(c for c, _ in latest.values()), total / (3 * h * w)))
    return [p[2] for p in parts], history, info
