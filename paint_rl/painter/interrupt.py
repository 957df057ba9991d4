"""Ctrl-C while painting: the painter finishes its step and keeps the painting so far.

A :class:`StopRequest` is a flag the painter's loops read between steps. While
:meth:`StopRequest.on_sigint` is active (in the main thread only), the first SIGINT sets it and logs
that the painting so far will be kept; the handler that was there before is put back at once, so
a second Ctrl-C interrupts as usual (``KeyboardInterrupt``). Outside the main thread, and where
SIGINT is ignored (a job a shell started in the background, ``nohup``-style, gets it ignored so that
the terminal's Ctrl-C leaves it alone), nothing is installed and Ctrl-C behaves as it did.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)

__all__ = ["StopRequest"]


class StopRequest:
    """A stop flag: ``stop()`` is true once :meth:`request` was called (by hand or by Ctrl-C)."""

    def __init__(self) -> None:
        self.requested = False
        self._previous = None

    def __call__(self) -> bool:
        return self.requested

    def request(self) -> None:
        self.requested = True

    def _on_sigint(self, signum, frame) -> None:
        self.request()
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)  # a second Ctrl-C interrupts as usual
            self._previous = None
        log.warning("interrupted: keeping the painting so far after this step (Ctrl-C again to abort)")

    @contextmanager
    def on_sigint(self) -> Iterator[StopRequest]:
        """Within the block, the first SIGINT requests the stop instead of raising (main thread
        only, and only where SIGINT is not ignored)."""
        if (
            threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        ):
            yield self
            return
        previous = signal.signal(signal.SIGINT, self._on_sigint)
        # None: a handler not set from Python; put Python's own back then
        self._previous = signal.default_int_handler if previous is None else previous
        try:
            yield self
        finally:
            if self._previous is not None:
                signal.signal(signal.SIGINT, self._previous)
                self._previous = None
