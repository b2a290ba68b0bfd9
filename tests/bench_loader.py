"""Load a file of bench/ into a test by its path, never by adding bench/ to ``sys.path``.

A bench script puts its own folder on ``sys.path`` for its helpers (``from _results import ...``), so a
script loaded here imports them as it does when run; a helper (``bench/_worktree.py``) is a file like any
other.  Each file is loaded once and registered under its file name (``sys.modules["_worktree"]``), so a
script that imports a helper a test loaded first gets that same module.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

BENCH_DIR = Path(__file__).resolve().parents[1] / "bench"


def bench_module(name: str) -> ModuleType:
    """``bench/NAME.py`` as module ``NAME`` (loaded on the first call, the same module after)."""
    path = BENCH_DIR / f"{name}.py"
    loaded = sys.modules.get(name)
    if loaded is not None and Path(getattr(loaded, "__file__", "")).resolve() == path:
        return loaded
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None or not path.is_file():
        raise FileNotFoundError(f"no bench file {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # before it runs: its dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module
