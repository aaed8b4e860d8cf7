"""Argument types shared by the subcommands: a bad value is refused by the parser, in one
line naming the option (grc_hil/cli.py)."""

from __future__ import annotations

import argparse


def seed(text: str) -> int:
    """A seed of the emulator's noise, a search or a plant set: an integer ≥ 0 (numpy's
    SeedSequence takes no negative one)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value
