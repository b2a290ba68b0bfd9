"""The generated files at run time: where one is (:func:`generated_file`) and the generated batched
NumPy module imported from its path (:func:`load_python`), for the simulator's backends and the one
angle wrap (quadgen/sim/reference/angles.py)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from quadgen.codegen.paths import generated_dir

__all__ = ["GeneratedCodeMissing", "generated_file", "load_python"]


class GeneratedCodeMissing(FileNotFoundError):
    """A generated file is not where the package or the checkout keeps it."""


def generated_file(rel: str) -> Path:
    """The generated file ``rel`` (relative to generated/), or :class:`GeneratedCodeMissing` naming the fix."""
    path = generated_dir() / rel
    if not path.exists():
        raise GeneratedCodeMissing(
            f"generated code not found: {path}; run `make codegen` (python -m quadgen.codegen) in a "
            "quadgen checkout, or set QUADGEN_GENERATED_DIR to a generated/ tree"
        )
    return path


def load_python(path: Path) -> ModuleType:
    """The generated Python module at ``path``, imported once per interpreter as ``quadgen_generated_sim``."""
    spec = importlib.util.spec_from_file_location("quadgen_generated_sim", path)
    if spec is None or spec.loader is None:  # pragma: no cover - a .py path always has a loader
        raise ImportError(f"cannot import {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("quadgen_generated_sim", mod)
    spec.loader.exec_module(mod)
    return mod
