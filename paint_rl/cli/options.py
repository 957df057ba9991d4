"""Argument types shared by the sub-commands: counts checked by argparse, so a bad value is a usage error."""

from __future__ import annotations

import argparse

__all__ = ["count"]


def count(minimum: int):
    """An argparse ``type``: an integer ``>= minimum`` (argparse exits 2 naming the option otherwise)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse
