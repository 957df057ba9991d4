"""What every bench script ends with: its results written as JSON where ``--out`` says."""

from __future__ import annotations

import json
from pathlib import Path

from paint_rl.render.files import write_text_atomic


def write_json(path: str | Path, payload: dict) -> Path:
    """Write ``payload`` to ``path`` (parents created), say where, and return the path."""
    out = write_text_atomic(path, json.dumps(payload, indent=2))  # never half a file
    print(f"wrote {out}")
    return out
