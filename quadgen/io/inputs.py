"""Command-line values checked where they are parsed: seeds, counts, durations.

Each is an ``argparse`` type: a bad value is argparse's error naming the option, before anything
runs.  :class:`InputError` is the error of other user input that has no more specific class.

Every user error reaches the user in one form, :func:`error_line`: ``quadgen CMD: error: MESSAGE`` on
stderr, exit status 2.  ``quadgen``'s dispatcher (:func:`quadgen.cli.main`) prints it for the user-error
classes it knows, and makes argparse's errors :class:`InputError` too (:func:`raise_usage_error`:
the line without argparse's usage lines); a command that is also called on its own (``linearize``,
``certify``) prints the same line itself.
"""

from __future__ import annotations

import argparse
import math

__all__ = ["MAX_SEEDS", "MAX_VEHICLE_STEPS", "InputError", "OneLineParser", "check_batch", "error_line", "nonneg_float",
           "nonneg_int", "positive_int", "raise_usage_error", "seed", "seed_count"]


class InputError(ValueError):
    """Bad user input (a value, a file, a combination of options); the message says which and why."""


def error_line(prog: str, message: object) -> str:
    """The one form of a user error: ``PROG: error: MESSAGE`` (``prog`` is ``quadgen CMD``)."""
    return f"{prog}: error: {message}"


def raise_usage_error(parser: argparse.ArgumentParser, message: str) -> None:
    """``ArgumentParser.error`` that raises :class:`InputError` (one line, exit 2 where it is printed)
    instead of printing the usage and exiting."""
    raise InputError(message)


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are :class:`InputError` (:func:`raise_usage_error`)."""

    error = raise_usage_error  # type: ignore[assignment]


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


#: Most seeds one call flies (:func:`seed_count`): every seed is one vehicle of one batch whose whole
#: flight is logged (38 doubles per vehicle and agent step and gain setting), so ``--seeds 100000000000``
#: asked for a list of 1e11 seeds before the first flight.  1000 flights of the paper's 45 s task are
#: 0.9e6 vehicle agent-steps, about 0.3 GB of flight log per gain setting.
MAX_SEEDS = 1000
#: Most seeds x agent steps one call flies (:func:`check_batch`, once the trajectory is known): a longer
#: trajectory holds fewer seeds.
MAX_VEHICLE_STEPS = 1_000_000


def seed_count(text: str) -> int:
    """A number of seeds: a whole number from 1 to :data:`MAX_SEEDS`."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be at least 1")
    if value > MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"{value} seeds: one call flies at most {MAX_SEEDS} (each seed is a vehicle "
                                         "of one batch, logged whole); split the seeds over calls with --seed")
    return value


def check_batch(seeds: int, agent_steps: int, option: str = "--seeds",
                hint: str = "split the rest over calls with --seed") -> None:
    """InputError when ``seeds`` flights of ``agent_steps`` agent steps exceed :data:`MAX_VEHICLE_STEPS`
    (``hint``: what the user does about it, for the command's own options)."""
    if seeds * agent_steps > MAX_VEHICLE_STEPS:
        most = max(1, MAX_VEHICLE_STEPS // max(agent_steps, 1))
        raise InputError(f"{option} {seeds}: {seeds} flights of {agent_steps} agent steps are more than one call "
                         f"holds ({MAX_VEHICLE_STEPS:.0e} vehicle agent-steps); at most {most} flights on this "
                         f"trajectory: {hint}")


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
