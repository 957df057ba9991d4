"""Keep glibc's ``malloc`` from handing freed memory back to the system after every batch step.

The painters allocate and free tensors of one to a few tens of MB at each batch step (the
candidates' coverage maps of the greedy searches, the observations, the windows). With glibc's
defaults, freeing such a block at the top of the heap returns it to the system (or unmaps it),
so the next step's allocation of the same size faults all its pages in again. Measured on the
2-core development CPU, one torch thread: the greedy search in windows spent a third of its time
that way on 400 x 400 patches (1.62 s against 1.08 s a patch), the whole-image greedy search a
fifth of its 20,000 strokes on the sample (2.23 s against 1.75 s), the bundled policy 4 %
(docs/performance.md, "The allocator").

:func:`tune_allocator` sets glibc's ``M_TOP_PAD`` (``mallopt``): the heap keeps up to that much
free memory at its top instead of trimming it. Peak memory does not grow: the pad is memory the
process just freed and allocates again at the next step. The ``paint-rl`` commands and
``train.py`` call it at start; a library user can call it too. It does nothing where the C
library is not glibc, where the user set glibc's own knobs (``MALLOC_TOP_PAD_``,
``GLIBC_TUNABLES``), or with ``PAINT_RL_MALLOC=default`` (glibc as it comes).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os

log = logging.getLogger(__name__)

__all__ = ["TOP_PAD", "tune_allocator"]

#: Free memory glibc keeps at the top of the heap (bytes): more than the largest temporary the
#: painters free at each step at their default sizes.
TOP_PAD = 64 << 20

_M_TOP_PAD = -2  # glibc's malloc.h


def tune_allocator(top_pad: int = TOP_PAD) -> bool:
    """Set glibc's ``M_TOP_PAD`` to ``top_pad`` bytes for this process; returns whether it was set.
    An unknown ``PAINT_RL_MALLOC`` value is warned about and leaves ``malloc`` as it is.

    Raises:
        ValueError: ``top_pad`` is negative or over 2 GiB.
    """
    if not 0 <= int(top_pad) < 1 << 31:
        raise ValueError(f"top_pad must lie in [0, 2 GiB), got {top_pad}")
    setting = os.environ.get("PAINT_RL_MALLOC", "tuned")
    if setting not in ("tuned", "default"):
        log.warning("PAINT_RL_MALLOC=%s: expected 'tuned' or 'default'; malloc left as it is", setting)
        return False
    if setting == "default":
        log.debug("PAINT_RL_MALLOC=default: glibc's malloc left as it is")
        return False
    if "MALLOC_TOP_PAD_" in os.environ or "GLIBC_TUNABLES" in os.environ:
        log.debug("glibc's malloc is set by the environment; left as it is")
        return False
    libc = _glibc()
    if libc is None:
        return False
    done = bool(libc.mallopt(_M_TOP_PAD, int(top_pad)))
    log.debug("mallopt(M_TOP_PAD, %d): %s", top_pad, "set" if done else "refused")
    return done


def _glibc():
    """glibc's handle, or ``None`` where the C library is another (macOS, Windows, musl)."""
    name = ctypes.util.find_library("c")
    if not name:
        return None
    try:
        libc = ctypes.CDLL(name)
        libc.gnu_get_libc_version.restype = ctypes.c_char_p
        libc.gnu_get_libc_version()
    except (OSError, AttributeError):
        return None
    libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    libc.mallopt.restype = ctypes.c_int
    return libc
