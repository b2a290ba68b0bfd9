"""Atomic JSON writes for the benchmarks' results."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def check_name(name: str) -> str:
    """``name`` if it is a plain file name (what ``write_json`` writes to bench/results/), else ValueError."""
    if Path(name).name != name or name in ("", ".", ".."):
        raise ValueError(f"results name must be a plain file name in bench/results, got {name!r}")
    return name


def write_json(name: str, data: Any) -> Path:
    """Write ``bench/results/<name>`` atomically (temporary file, then rename); ``name`` is a file name."""
    check_name(name)
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / name
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=RESULTS_DIR)
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
    return path
