"""Keep glibc's ``malloc`` from handing freed memory back to the system after every batch step.

The painters allocate and free tensors of one to a few tens of MB at each batch step (the
candidates' coverage maps of the greedy searches, the observations, the windows). With glibc's
defaults, freeing such a block returns it to the system (the heap's top is trimmed, or the block
was mapped on its own), so the next step's allocation of the same size faults all its pages in
again. Measured on the 2-core development CPU, one torch thread: the greedy search in windows
took 1.66 s a 400 x 400 patch that way against 1.21 s without, the whole-image greedy search 2.68 s
for the sample's 20,000 strokes against 2.03 s (docs/performance.md, "The allocator").

:func:`tune_allocator` sets three of glibc's ``mallopt`` options:

* ``M_MMAP_THRESHOLD`` 32 MiB (glibc's largest): blocks below it come from the heap, not from a
  mapping of their own that is unmapped when freed;
* ``M_TRIM_THRESHOLD`` 256 MiB: the heap's top is returned to the system only beyond that much;
* ``M_TOP_PAD`` 64 MiB: the heap grows by that much more than asked.

Setting any of them turns off glibc's own adaptive threshold, which is why all three are set:
``M_TOP_PAD`` alone left blocks over 128 KiB mapped one by one, and a training run 28 % slower.
With the three, the greedy searches are faster, the policy painter and training as fast as
before, and peak memory the same (the memory kept is what the process just freed and allocates
again at the next step).

The ``paint-rl`` commands call it at start and every training job (``train.py``, ``paint-rl train``,
each job of a sweep, in whatever process its launcher runs it) before it trains; a library user
can call it too. It
does nothing where the C library is not glibc, where the user set glibc's own knobs
(``MALLOC_*_`` variables, ``GLIBC_TUNABLES``), or with ``PAINT_RL_MALLOC=default`` (glibc as it
comes).
"""

from __future__ import annotations

import ctypes
import logging
import os

log = logging.getLogger(__name__)

__all__ = ["MALLOC_OPTIONS", "tune_allocator"]

#: ``mallopt`` options (glibc's ``malloc.h`` numbers) and the values set, in bytes.
MALLOC_OPTIONS = {
    "M_MMAP_THRESHOLD": (-3, 32 << 20),
    "M_TRIM_THRESHOLD": (-1, 256 << 20),
    "M_TOP_PAD": (-2, 64 << 20),
}
_USER_KNOBS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "GLIBC_TUNABLES")


def tune_allocator() -> bool:
    """Set :data:`MALLOC_OPTIONS` with glibc's ``mallopt`` for this process; returns whether all
    were set. An unknown ``PAINT_RL_MALLOC`` value is warned about and leaves ``malloc`` as it is."""
    setting = os.environ.get("PAINT_RL_MALLOC", "tuned")
    if setting not in ("tuned", "default"):
        log.warning("PAINT_RL_MALLOC=%s: expected 'tuned' or 'default'; malloc left as it is", setting)
        return False
    if setting == "default":
        log.debug("PAINT_RL_MALLOC=default: glibc's malloc left as it is")
        return False
    if any(name in os.environ for name in _USER_KNOBS):
        log.debug("glibc's malloc is set by the environment; left as it is")
        return False
    libc = _glibc()
    if libc is None:
        return False
    done = True
    for name, (option, value) in MALLOC_OPTIONS.items():
        ok = bool(libc.mallopt(option, value))
        log.debug("mallopt(%s, %d): %s", name, value, "set" if ok else "refused")
        done &= ok
    return done


def _glibc():
    """glibc's handle, or ``None`` where the C library is another (macOS, Windows, musl).

    The process's own symbols are searched (``CDLL(None)``): the C library is already loaded, and
    ``ctypes.util.find_library`` would start a subprocess at every command's start.
    """
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version.restype = ctypes.c_char_p
        libc.gnu_get_libc_version()
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return None
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return libc
