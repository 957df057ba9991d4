"""Progress bars for long work: tqdm on a terminal, plain lines in a log file.

On a terminal the bar redraws itself in place (in a notebook it is tqdm's widget). Where stderr is
a file or a pipe (a SLURM log, CI, ``2> log``), tqdm's carriage-return redraws would pile up as one
endless line, ten a second; there the bar writes one whole line at most every
:data:`LOG_INTERVAL` seconds, and a last one when done.
"""

from __future__ import annotations

import sys

#: seconds between two progress lines when stderr is not a terminal
LOG_INTERVAL = 30.0
#: such a line: no bar to draw, the counts, times and the bar's notes (loss, scale...)
LOG_FORMAT = "{desc}: {percentage:3.0f}% {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}{postfix}]"


class _Lines:
    """A file for tqdm that turns each redraw (``"\\r" + bar``) into a line of its own."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> int:
        line = text.replace("\r", "").rstrip()
        if line:
            self.stream.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def progress_bar(total: int, unit: str, desc: str | None = None, initial: int = 0):
    """A ``tqdm`` bar over ``total`` items, on stderr, suited to what stderr is (module docstring)."""
    stream = sys.stderr
    if "ipykernel" in sys.modules:  # a notebook: tqdm's widget
        from tqdm.auto import tqdm

        return tqdm(total=total, initial=initial, unit=unit, desc=desc, dynamic_ncols=True)
    from tqdm import tqdm

    if getattr(stream, "isatty", lambda: False)():
        return tqdm(total=total, initial=initial, unit=unit, desc=desc, dynamic_ncols=True, file=stream)
    return tqdm(
        total=total,
        initial=initial,
        unit=unit,
        desc=desc,
        file=_Lines(stream),
        mininterval=LOG_INTERVAL,
        bar_format=LOG_FORMAT,
    )
