"""Command-line values checked where they are parsed: seeds, counts, durations.

Each is an ``argparse`` type: a bad value is argparse's usual one-line error (exit 2) naming the
option, before anything runs.  :class:`InputError` is the error of other user input that has no
more specific class; ``quadgen``'s dispatcher reports it in one line.
"""

from __future__ import annotations

import argparse
import math

__all__ = ["InputError", "nonneg_float", "nonneg_int", "positive_int", "seed"]


class InputError(ValueError):
    """Bad user input (a value, a file, a combination of options); the message says which and why."""


def _int(text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def seed(text: str) -> int:
    """A random seed: a whole number >= 0 (numpy's SeedSequence refuses negative ones)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; seeds are whole numbers >= 0")
    return value


def nonneg_int(text: str) -> int:
    """A whole number >= 0."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; give a whole number >= 0")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be at least 1")
    return value


def nonneg_float(text: str) -> float:
    """A finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"{text} is not a finite number >= 0")
    return value
