"""``python -m paint_rl.cli ...``: the same as ``paint-rl ...``."""

import sys

from paint_rl.cli import main

sys.exit(main())
