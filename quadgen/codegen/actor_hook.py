"""Hook for the deployed actor's C code (quadgen/deploy/actor_export.py, written separately).

When ``quadgen.deploy.actor_export`` provides ``render_actor_c(arrays, source) -> {filename: text}``
and a trained actor is shipped, its files are rendered into ``generated/c`` with everything else.
The arrays come from ``actor_export.default_actor_arrays() -> (arrays, source)`` when that exists.
TODO(actor): settle with quadgen/deploy which shipped actor ``make codegen`` bakes in; until then, with
no ``default_actor_arrays``, no actor file is rendered and code generation goes on without it.
"""

from __future__ import annotations

import importlib
from typing import Any


def _actor_export() -> Any | None:
    try:
        return importlib.import_module("quadgen.deploy.actor_export")
    except ModuleNotFoundError as exc:
        if exc.name not in ("quadgen.deploy", "quadgen.deploy.actor_export"):
            raise
        return None


def render_actor() -> dict[str, str]:
    """The actor's generated files by path under ``generated/`` (empty until the exporter is there)."""
    mod = _actor_export()
    if mod is None or not hasattr(mod, "render_actor_c") or not hasattr(mod, "default_actor_arrays"):
        return {}
    arrays, source = mod.default_actor_arrays()
    files = mod.render_actor_c(arrays, source)
    return {f"c/{name}": text for name, text in sorted(files.items())}
