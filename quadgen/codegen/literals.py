"""Numeric literals that round-trip exactly: Python/C double and C float (``f`` suffix).

A C float literal must carry a ``.`` or an exponent before its ``f`` ("2f" is not C; "2.0f" is), and
parse back to the very float32 the model constant rounds to.  Non-finite constants have no literal
and are refused.
"""

from __future__ import annotations

import math

import numpy as np


def _check_finite(v: float) -> None:
    if not math.isfinite(v):
        raise ValueError(f"constant {v!r} has no finite literal; keep non-finite values out of the model")


def double_literal(v: float) -> str:
    """Shortest round-trip double literal, valid in Python and C (always has '.' or 'e')."""
    _check_finite(v)
    s = repr(float(v))
    if not any(ch in s for ch in ".en"):
        s += ".0"
    if float(s) != v:  # pragma: no cover - repr round-trips by definition
        raise AssertionError(s)
    return s


def float_literal(v: float) -> str:
    """Shortest C float literal (``f`` suffix) of ``float32(v)``, e.g. ``2.0f``, ``0.70710677f``, ``1e+30f``."""
    _check_finite(v)
    with np.errstate(over="ignore"):
        f = np.float32(v)
    if not np.isfinite(f):
        raise ValueError(f"constant {v!r} overflows float32")
    a = abs(float(f))
    if a == 0.0 or 1e-4 <= a < 1e7:
        s = np.format_float_positional(f, unique=True, trim="0")
    else:
        s = np.format_float_scientific(f, unique=True, trim="0")
    if np.float32(s) != f:
        raise AssertionError(f"float literal {s!r} does not round-trip {v!r}")
    return s + "f"
