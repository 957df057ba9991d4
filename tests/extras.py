"""Markers for tests that need an optional extra: they skip when it is absent, fail under CI where it is required.

``PAINT_RL_REQUIRE_EXTRAS=1`` (set by ``.ci/run``, which installs every extra) turns each skip into a
run, so a broken install fails instead of hiding behind a skip.
"""

from __future__ import annotations

import importlib.util
import os

import pytest

REQUIRED = os.environ.get("PAINT_RL_REQUIRE_EXTRAS", "") not in ("", "0")


def installed(module: str) -> bool:
    """Whether ``module`` can be imported; never raises (a missing parent package counts as absent)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def needs(module: str, extra: str) -> pytest.MarkDecorator:
    """Skip unless ``module`` (from the optional ``extra``) is installed, or always run when required."""
    return pytest.mark.skipif(
        not installed(module) and not REQUIRED,
        reason=f"needs the optional {extra!r} extra ({module}); pip install -e '.[{extra}]'",
    )
