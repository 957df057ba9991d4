"""How busy the machine is (paint_rl.cli.load) and the painter's default thread count from it."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from paint_rl.cli.load import CpuSample, other_cores_busy, sample
from paint_rl.cli.paint import default_threads

STAT = "cpu  {user} 0 {system} {idle} 5 0 0 0 0 0\ncpu0 1 2 3 4 5 6 7 8 9 10\n"
SELF = "4242 (paint rl) R 1 2 3 4 5 6 7 8 9 10 {utime} {stime} 0 0 20 0 1 0\n"


def test_sample_reads_the_machine_and_this_process():
    s = sample(STAT.format(user=100, system=50, idle=800), SELF.format(utime=30, stime=10))
    assert (s.busy, s.total, s.mine) == (150, 955, 40)  # iowait counts as idle; "(paint rl)" parsed
    assert sample("garbage", SELF.format(utime=1, stime=1)) is None
    real = sample()  # this machine's /proc
    assert real is None or (0 <= real.busy <= real.total and real.mine >= 0)


def test_other_cores_busy_subtracts_this_process():
    t0 = CpuSample(10.0, busy=1000, total=5000, mine=100)
    # 1 s on 2 cores = 200 ticks: this process used 100 of the 150 busy ones, others 50 (half a core)
    t1 = CpuSample(11.0, busy=1150, total=5200, mine=200)
    assert other_cores_busy(t0, t1, cores=2) == 0.5
    alone = CpuSample(11.0, busy=1100, total=5200, mine=200)  # all the busy time was ours
    assert other_cores_busy(t0, alone, cores=2) == 0.0
    too_short = CpuSample(10.1, busy=1010, total=5020, mine=110)
    assert other_cores_busy(t0, too_short, cores=2) is None
    assert other_cores_busy(None, t1, cores=2) is None


def test_default_threads_from_the_cpu_sample_beats_a_stale_load_average():
    t0 = CpuSample(10.0, busy=1000, total=5000, mine=100)
    idle = CpuSample(11.5, busy=1160, total=5300, mine=250)  # others: 10 ticks of 300 on 2 cores
    busy = CpuSample(11.5, busy=1300, total=5300, mine=150)  # others: 150 ticks, a whole core
    stale = "1.90 1.20 0.80 1/300 4242"  # a minute-long average still high after setup.sh
    assert default_threads(stale, cores=2, since=t0, now=idle) == 2
    assert default_threads("0.00 0.00 0.00 1/300 4242", cores=2, since=t0, now=busy) == 1
    assert default_threads(stale, cores=1, since=t0, now=idle) == 1
    # no usable sample: the load-average rule
    assert default_threads(stale, cores=2, since=None) == 1
    assert default_threads("0.10 0.20 0.30 1/300 4242", cores=2, since=t0, now=t0) == 2


def test_a_spinning_process_is_seen_as_busy():
    """Measured for real: another process burning a core while this one sleeps."""
    spin = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        t0 = sample()
        if t0 is None:
            pytest.skip("no /proc on this machine")
        time.sleep(0.6)
        busy = other_cores_busy(t0)
    finally:
        spin.kill()
        spin.wait()
    assert busy is not None and busy > 0.5


def test_set_threads_takes_the_option_or_chooses_from_the_load(monkeypatch):
    import argparse

    import torch

    from paint_rl.cli import paint

    before = torch.get_num_threads()
    try:
        assert paint.set_threads(argparse.Namespace(threads=1)) == 1 and torch.get_num_threads() == 1
        torch.set_num_threads(2)
        assert paint.set_threads(argparse.Namespace(threads=0)) == 0  # torch's default: left alone
        assert torch.get_num_threads() == 2
        monkeypatch.setattr(paint, "default_threads", lambda since=None: 1)
        assert paint.set_threads(argparse.Namespace(threads=None)) == 1 and torch.get_num_threads() == 1
        assert paint.set_threads(argparse.Namespace()) == 1  # a command without the option
    finally:
        torch.set_num_threads(before)
