"""Hook for the deployed actor's C code (rendered by quadgen/deploy/actor_export.py).

``make codegen`` renders ``actor_export.render_actor_c(*actor_export.default_actor_arrays())`` into
``generated/c`` with everything else: the shipped default (nominal) agent,
``quadgen/data/default_agent.pt``.  The import is lazy and optional so that the model and the
simulator generate without the deploy package; without it, no actor file is rendered.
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
