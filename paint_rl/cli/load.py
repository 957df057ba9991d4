"""How busy the machine is, measured over a stretch of time the command spends anyway.

``paint-rl`` takes a :func:`sample` when a command starts (:func:`paint_rl.cli.main`, before torch
loads) and another when the command chooses its thread count: the CPU time the *other* processes used in
between (the machine's busy time from ``/proc/stat`` less this process's own from
``/proc/self/stat``) says whether the cores are free. The one-minute load average says the same
only a minute late: right after ``scripts/setup.sh`` or another command it still reads "busy" on an
idle machine, and the painter used to fall back to one core there (``docs/painting.md``, "Speed"
and "Both cores").
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CpuSample", "other_cores_busy", "sample"]

#: the shortest stretch (seconds) whose CPU times say anything (the kernel counts in 10 ms ticks)
MIN_SECONDS = 0.25


@dataclass(frozen=True)
class CpuSample:
    """``seconds`` (``time.monotonic()``), the machine's ``busy`` and ``total`` clock ticks over all
    cores, and this process's own ticks (``mine``: user + system, all its threads)."""

    seconds: float
    busy: int
    total: int
    mine: int


def sample(stat: str | None = None, self_stat: str | None = None) -> CpuSample | None:
    """The machine's and this process's CPU times now (``None`` where ``/proc`` is missing or
    unreadable). ``stat`` and ``self_stat`` replace the two files' text (tests)."""
    try:
        stat = Path("/proc/stat").read_text() if stat is None else stat
        self_stat = Path("/proc/self/stat").read_text() if self_stat is None else self_stat
        cpu = [int(v) for v in stat.splitlines()[0].split()[1:]]
        # user nice system idle iowait irq softirq steal (guest time is already in user)
        idle = cpu[3] + (cpu[4] if len(cpu) > 4 else 0)
        total = sum(cpu[:8])
        # /proc/self/stat: "pid (comm) state ..."; utime and stime are fields 14 and 15
        fields = self_stat.rsplit(")", 1)[1].split()
        mine = int(fields[11]) + int(fields[12])
    except (OSError, ValueError, IndexError):
        return None
    return CpuSample(time.monotonic(), total - idle, total, mine)


def other_cores_busy(
    since: CpuSample | None, now: CpuSample | None = None, cores: int | None = None
) -> float | None:
    """How many cores the other processes kept busy on average between ``since`` and ``now``
    (default: a sample taken now); ``None`` when either sample is missing or the stretch is
    shorter than :data:`MIN_SECONDS`."""
    if since is None:
        return None
    now = sample() if now is None else now
    if now is None or now.seconds - since.seconds < MIN_SECONDS:
        return None
    total = now.total - since.total
    if total <= 0:
        return None
    cores = cores or os.cpu_count() or 1
    others = max(0, (now.busy - since.busy) - (now.mine - since.mine))
    return cores * others / total
