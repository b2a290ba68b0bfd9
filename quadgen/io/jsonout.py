"""Strict JSON for every ``--json`` report and JSON file: RFC 8259, no ``NaN`` or ``Infinity``.

A value that is not a finite number (a diverged flight's RMSE, a standard error of one seed) is
written as ``null``; numpy scalars and arrays become numbers and lists, paths strings.  Each report
carries a ``units`` map from its keys to their units (``"rad"``, ``"s"``, ``"1"`` for a pure number).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any

import numpy as np

__all__ = ["dumps", "strict"]


def strict(obj: Any) -> Any:
    """``obj`` with non-finite floats as None and numpy / path values as plain JSON types."""
    if isinstance(obj, Mapping):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, PurePath):
        return str(obj)
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`strict` (``obj``) with ``allow_nan=False``."""
    return json.dumps(strict(obj), allow_nan=False, **kwargs)
