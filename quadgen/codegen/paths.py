"""Where quadgen's trees live: the templates, the generated tree, the shipped configs, the firmware harness
and the PX4 module's source.

Two layouts, found in this order:

- a **source checkout**: the ``quadgen`` package beside ``templates/``, ``generated/``, ``configs/``,
  ``firmware/`` and ``px4_app/`` at the repository top level (:data:`ROOT`);
  ``make codegen`` writes ``generated/`` and ``codegen --check`` guards it there;
- an **installed package** (a wheel): the same trees inside the package, as ``quadgen/_templates``,
  ``quadgen/_generated``, ``quadgen/_configs``, ``quadgen/_firmware`` and ``quadgen/_px4_app``
  (``setup.py`` copies them in when the wheel is built), read where the package is installed.

``QUADGEN_GENERATED_DIR`` overrides the generated tree in both (a tree written by
``quadgen codegen --out DIR``).  Every module that needs one of these paths takes it from here.
"""

from __future__ import annotations

import os
from pathlib import Path

import quadgen
from quadgen.data import artefacts

#: The quadgen package folder and the folder above it (the repository top level in a checkout,
#: ``site-packages`` when installed: file names relative to it read ``quadgen/data/...`` in both).
PACKAGE = Path(quadgen.__file__).resolve().parent
ROOT = PACKAGE.parent
#: The trees shipped beside the package in a checkout and inside it when installed (``_`` + name).
TREES: tuple[str, ...] = ("generated", "templates", "configs", "firmware", "px4_app")
#: Whether the package runs from a source checkout (its trees at :data:`ROOT`) rather than installed:
#: the checkout's ``templates/`` first, then the installed copy; with neither, the checkout's layout
#: (whose messages say what is missing).
CHECKOUT = (ROOT / "templates").is_dir() or not (PACKAGE / "_templates").is_dir()


def tree(name: str) -> Path:
    """The folder of tree ``name`` (one of :data:`TREES`): ``ROOT/name`` in a checkout, else
    ``PACKAGE/_name`` of the installed package."""
    if name not in TREES:
        raise ValueError(f"unknown tree {name!r}; known: {', '.join(TREES)}")
    return ROOT / name if CHECKOUT else PACKAGE / f"_{name}"


TEMPLATES = tree("templates")
#: The files shipped with the package (agents, their envelopes and actor weights, parameters; their names:
#: quadgen/data/artefacts.py).
DATA = artefacts.DATA_DIR
#: The shipped nominal agent, whose actor ``make codegen`` bakes into generated/c.
DEFAULT_AGENT = artefacts.shipped_path(artefacts.DEFAULT_AGENT)


def generated_dir() -> Path:
    """The generated tree: ``QUADGEN_GENERATED_DIR`` when set, else the checkout's ``generated/`` or
    the installed package's copy."""
    env = os.environ.get("QUADGEN_GENERATED_DIR")
    return Path(env) if env else tree("generated")


def generated_is_shipped() -> bool:
    """Whether :func:`generated_dir` is the installed package's own copy (not a checkout's tree, not
    ``QUADGEN_GENERATED_DIR``): a tree that ``codegen`` and ``export --ship`` do not rewrite."""
    return not CHECKOUT and not os.environ.get("QUADGEN_GENERATED_DIR")


def templates_dir() -> Path:
    """The template tree (``templates/`` of the checkout, or the installed package's copy)."""
    if not TEMPLATES.is_dir():
        raise FileNotFoundError(
            f"templates not found at {TEMPLATES}: the quadgen package is incomplete (reinstall it, or run "
            "from a source checkout)"
        )
    return TEMPLATES


def configs_dir() -> Path:
    """The shipped training configs (``configs/`` of the checkout, or the installed package's copy)."""
    return tree("configs")


def firmware_dir() -> Path:
    """The target harness sources (``firmware/`` of the checkout, or the installed package's copy)."""
    return tree("firmware")


def px4_app_dir() -> Path:
    """The PX4 external module tree that ``quadgen px4`` builds into PX4 (``px4_app/`` of the checkout, or
    the installed package's copy); its CMake is told :func:`generated_dir`'s C (quadgen.px4.tree)."""
    return tree("px4_app")


def repo_relative(path: str | Path) -> str:
    """``path`` as generated files and records name it: relative to :data:`ROOT` when inside it
    (posix separators), else only its file name, so that no path of this machine is written."""
    p = Path(path).resolve()
    try:
        return p.relative_to(ROOT).as_posix()
    except ValueError:
        return p.name


def is_inside(path: str | Path, folder: str | Path) -> bool:
    """Whether ``path`` is ``folder`` or lies below it (both resolved)."""
    p, f = Path(path).resolve(), Path(folder).resolve()
    return p == f or f in p.parents
