"""The one error of the flight-log tools: a file that is not a readable ULog, or lacks what a command needs."""

from __future__ import annotations

__all__ = ["LogError"]


class LogError(ValueError):
    """A flight log cannot be read or analysed; the message names the file and what is wrong or missing.

    ``quadgen log``, ``replay`` and ``identify`` report it as one line and exit with status 2.
    """
