"""Where the templates and the generated tree live: at the repository top level, beside ``quadgen/``.

``QUADGEN_GENERATED_DIR`` overrides the generated tree (an installed package without the repository
can point it at a copy of ``generated/``).
"""

from __future__ import annotations

import os
from pathlib import Path

import quadgen

ROOT = Path(quadgen.__file__).resolve().parent.parent
TEMPLATES = ROOT / "templates"


def generated_dir() -> Path:
    """The generated tree (``generated/`` of the repository unless ``QUADGEN_GENERATED_DIR`` is set)."""
    env = os.environ.get("QUADGEN_GENERATED_DIR")
    return Path(env) if env else ROOT / "generated"


def templates_dir() -> Path:
    """The template tree (``templates/`` of the repository)."""
    if not TEMPLATES.is_dir():
        raise FileNotFoundError(
            f"templates not found at {TEMPLATES}: code generation runs from a quadgen source checkout"
        )
    return TEMPLATES
