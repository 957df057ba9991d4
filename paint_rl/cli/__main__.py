"""``python -m paint_rl.cli ...``: the same as ``paint-rl ...``."""

from paint_rl.cli import entry

entry()
