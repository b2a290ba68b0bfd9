"""The package's imports follow the layer order and form no cycle (docs/architecture.md).

Every ``import`` of every module of ``quadgen`` is read with :mod:`ast`, those inside functions
included (an import moved into a function still couples the modules; it only hides the coupling
until the function runs), and so are ``importlib.import_module("quadgen...")`` calls with a literal
name; imports under ``if TYPE_CHECKING:`` (for annotations, never run) are not.  The rules:

- no cycle between modules, at any depth;
- a module imports only from its own package or from a package of a lower rank (:data:`RANKS`);
  packages of the same rank are independent of each other;
- a command-line module (``*_cli``, ``__main__``) ranks above every package and below
  :mod:`quadgen.cli`; it is imported by :mod:`quadgen.cli` only (a CLI module is never a library);
- every ``main``/``*_main`` function lives in a command-line module, whose public functions and
  classes are its ``*_main`` functions only (it parses and calls);
- imports sit at the top of a module; only an optional heavy dependency (:data:`DEFERRED_OK`) may be
  imported inside a function, so that the code paths which do not need it run without it.

Known exceptions are listed by name in the ``KNOWN_*`` tables; each entry must still occur (the
tables can only shrink) and nothing outside them may break a rule.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "quadgen"

#: Rank of each package of ``quadgen`` (a module may import from a package of a lower rank only).
#: ``quadgen`` itself (the top-level ``__init__``), ``io`` and ``data`` are base utilities that every
#: layer uses.  ``tuning`` (the static-gain optimiser) sits beside ``rl`` and ``analysis``: all three
#: fly or linearise the simulator.  ``logs``, ``robustness`` and ``sweep`` are studies: they compare
#: what the layers below produce (a PX4 log against the simulator; the deployed agent, through its
#: run-time guard, against static gains over a matrix of conditions; a grid of trainings and their
#: tables), so they sit above ``deploy``.  ``px4`` (the PX4 SITL + SIH harness of ``quadgen px4``)
#: builds and flies the deployed module and reads its flight logs, so it sits above ``logs``.
#: ``vehicle`` (``quadgen vehicle``: a user's vehicle from its log to the files that fly it) chains
#: identification, the controller and the PX4 parameters, so it sits above ``px4``.
RANKS: dict[str, int] = {
    "quadgen": 0, "io": 0, "data": 0,
    "model": 1,
    "codegen": 2,
    "sim": 3,
    "rl": 4, "analysis": 4, "tuning": 4,
    "deploy": 5,
    "logs": 6, "robustness": 6, "sweep": 6,
    "px4": 7,
    "vehicle": 8,
}
#: Rank of the command-line modules (``*_cli``, ``__main__``) of any package, and of ``quadgen.cli``.
CLI_RANK, TOP_RANK = 9, 10
TOP_CLI = "quadgen.cli"
#: ``python -m quadgen``: the dispatcher under another name, the one module above it (it imports
#: :data:`TOP_CLI`).
MAIN_ALIAS, MAIN_RANK = "quadgen.__main__", TOP_RANK + 1

#: Rank of each subpackage of ``quadgen.sim`` (the simulator, split by concern): a reference trajectory
#: knows nothing of the conditions it is flown in; the conditions (disturbances, plant and gain files)
#: nothing of the flight that meets them; the engine flies both; scoring reads what a flight logged;
#: learning (the environments) sits on top of all four.  Command-line modules stay at ``quadgen.sim``.
SIM_RANKS: dict[str, int] = {"reference": 0, "conditions": 1, "engine": 2, "scoring": 3, "learning": 3}

#: Third-party packages that may be imported inside a function: heavy (a tenth of a second to
#: seconds to import) and needed only by the commands that use them, so that ``quadgen --help``,
#: every ``quadgen COMMAND --help`` and an input error come without them (tests/test_fast_start.py).
DEFERRED_OK = frozenset({"torch", "gymnasium", "ray", "optuna", "cvxpy", "matplotlib", "control", "scipy", "cma",
                         "pyulog", "pymavlink"})

# Known exceptions, each named (docs/architecture.md lists them).  The tables can only shrink: an entry
# that no longer occurs fails test_known_exceptions_only_shrink.

#: Imports against the layer order: (importing module, imported module).
KNOWN_UPWARD: frozenset[tuple[str, str]] = frozenset()
#: Import cycles, each named by its modules.
KNOWN_CYCLES: frozenset[frozenset[str]] = frozenset()
#: Imports inside functions: (module, imported module).
KNOWN_DEFERRED: frozenset[tuple[str, str]] = frozenset()
#: ``main``/``*_main`` functions outside command-line modules, and public helpers inside them:
#: (module, function).
KNOWN_CLI_SHAPE: frozenset[tuple[str, str]] = frozenset({
})


@dataclass(frozen=True)
class Import:
    """One import statement (or ``import_module`` call) of a module."""

    source: str  # importing module
    target: str  # imported module (a quadgen module or a third-party top-level name)
    line: int
    deferred: bool  # inside a function (or class) body

    def __str__(self) -> str:
        return f"{self.source}:{self.line} imports {self.target}{' (inside a function)' if self.deferred else ''}"


def module_name(path: Path) -> str:
    """``quadgen/sim/scoring/metrics.py`` -> ``quadgen.sim.scoring.metrics``;
    a package's ``__init__`` is the package."""
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def modules() -> dict[str, Path]:
    """Every module of the package by name."""
    return {module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


def _type_checking_only(tree: ast.Module) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:`` (imports for annotations only, never run)."""
    return {id(sub) for node in ast.walk(tree) if isinstance(node, ast.If)
            and "TYPE_CHECKING" in ast.unparse(node.test) for stmt in node.body for sub in ast.walk(stmt)}


def _in_functions(tree: ast.Module) -> set[int]:
    """ids of the nodes inside a function (or lambda) body: what does not run at import time."""
    return {id(sub) for node in ast.walk(tree) if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            for sub in ast.walk(node) if sub is not node}


def _resolve(name: str) -> str:
    """The quadgen module an imported dotted name refers to (``pkg.attr`` -> ``pkg``)."""
    mods = modules()
    while name not in mods and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def imports_of(name: str) -> list[Import]:
    """Every import of module ``name``: quadgen targets resolved to modules, others by top-level name."""
    path = modules()[name]
    tree = ast.parse(path.read_text(), filename=str(path))
    deferred = _in_functions(tree)
    annotations_only = _type_checking_only(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: list[Import] = []

    def add(target: str, node: ast.AST) -> None:
        if id(node) in annotations_only:
            return
        internal = target == "quadgen" or target.startswith("quadgen.")
        target = _resolve(target) if internal else target.split(".")[0]
        found.append(Import(name, target, node.lineno, id(node) in deferred))

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            if module == "__future__":
                continue
            for alias in node.names:
                full = f"{module}.{alias.name}"
                add(full if full in modules() else module, node)
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None))
              == "import_module" and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            add(node.args[0].value, node)
    return found


@cache
def all_imports() -> tuple[Import, ...]:
    return tuple(imp for name in modules() for imp in imports_of(name))


def internal_imports() -> Iterator[Import]:
    for imp in all_imports():
        if imp.target in modules() and imp.target != imp.source:
            yield imp


def is_cli(name: str) -> bool:
    """A command-line module: ``*_cli``, ``__main__`` or quadgen.cli."""
    last = name.rsplit(".", 1)[-1]
    return name == TOP_CLI or last.endswith("_cli") or last == "__main__"


def package_of(name: str) -> str:
    """``quadgen.sim.scoring.metrics`` -> ``sim``; ``quadgen`` -> ``quadgen``."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def rank(name: str) -> int:
    if name == MAIN_ALIAS:
        return MAIN_RANK
    if name == TOP_CLI:
        return TOP_RANK
    if is_cli(name):
        return CLI_RANK
    return RANKS[package_of(name)]


def cycles() -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    graph: dict[str, set[str]] = {m: set() for m in modules()}
    for imp in internal_imports():
        graph[imp.source].add(imp.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:  # recursion depth <= number of modules
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def layer_violations() -> set[tuple[str, str]]:
    """(importer, imported) pairs against the layer order."""
    bad: set[tuple[str, str]] = set()
    for imp in internal_imports():
        src, dst = imp.source, imp.target
        if is_cli(dst):
            if src != TOP_CLI and (src, dst) != (MAIN_ALIAS, TOP_CLI):
                bad.add((src, dst))
            continue
        if package_of(src) == package_of(dst) and not is_cli(src):
            continue
        if rank(dst) >= rank(src):
            bad.add((src, dst))
    return bad


def cli_shape_violations() -> set[tuple[str, str]]:
    """(module, function): a ``main``/``*_main`` outside a CLI module, or a public non-``*_main``
    function inside one."""
    bad: set[tuple[str, str]] = set()
    for name, path in modules().items():
        tree = ast.parse(path.read_text())
        for node in tree.body:
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                continue
            is_main = isinstance(node, ast.FunctionDef) and (node.name == "main" or node.name.endswith("_main"))
            if is_cli(name) and name != TOP_CLI:
                if not node.name.startswith("_") and not is_main:
                    bad.add((name, node.name))
            elif is_main and name != TOP_CLI:
                bad.add((name, node.name))
    return bad


def deferred_violations() -> set[tuple[str, str]]:
    """(module, imported): imports inside functions of anything but an optional heavy dependency."""
    return {(imp.source, imp.target) for imp in all_imports()
            if imp.deferred and imp.target.split(".")[0] not in DEFERRED_OK}


# ----------------------------------------------------------------------------------------- tests


def sim_part(name: str) -> str | None:
    """``quadgen.sim.engine.flight`` -> ``engine``; None outside a subpackage of ``quadgen.sim``."""
    parts = name.split(".")
    return parts[2] if len(parts) > 3 and parts[:2] == ["quadgen", "sim"] else None


def test_the_simulator_is_split_by_concern():
    """Every library module of quadgen.sim sits in a ranked subpackage, and imports only its own or a lower one."""
    loose = sorted(m for m, p in modules().items() if package_of(m) == "sim" and m != "quadgen.sim"
                   and sim_part(m) is None and not is_cli(m) and p.name != "__init__.py")
    assert not loose, f"quadgen.sim modules outside a subpackage (docs/architecture.md): {loose}"
    parts = {sim_part(m) for m in modules()} - {None}
    assert parts == set(SIM_RANKS), f"unranked or vanished subpackages of quadgen.sim: {parts ^ set(SIM_RANKS)}"
    bad = [str(i) for i in internal_imports() if sim_part(i.source) and sim_part(i.target)
           and sim_part(i.source) != sim_part(i.target)
           and SIM_RANKS[sim_part(i.target)] >= SIM_RANKS[sim_part(i.source)]]
    assert not bad, "imports against quadgen.sim's subpackage order:\n" + "\n".join(bad)



def test_every_package_has_a_rank():
    unranked = sorted({package_of(m) for m in modules() if m not in (TOP_CLI, MAIN_ALIAS)} - set(RANKS))
    assert not unranked, f"packages without a layer rank (add them to RANKS and docs/architecture.md): {unranked}"


def test_no_import_cycle():
    found = {frozenset(c) for c in cycles()}
    new = [sorted(c) for c in found - KNOWN_CYCLES]
    assert not new, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in new)


def test_imports_follow_the_layer_order():
    bad = layer_violations() - KNOWN_UPWARD
    lines = [str(i) for i in internal_imports() if (i.source, i.target) in bad]
    assert not lines, "imports against the layer order (docs/architecture.md):\n" + "\n".join(lines)


def test_commands_live_in_cli_modules():
    bad = cli_shape_violations() - KNOWN_CLI_SHAPE
    assert not bad, ("a main function outside a *_cli module, or a library function inside one: "
                     + ", ".join(f"{m}.{f}" for m, f in sorted(bad)))


def test_imports_at_the_top():
    bad = deferred_violations() - KNOWN_DEFERRED
    lines = [str(i) for i in all_imports() if i.deferred and (i.source, i.target) in bad]
    assert not lines, "imports inside functions (only " + ", ".join(sorted(DEFERRED_OK)) + " may be):\n" + \
        "\n".join(lines)


def test_the_dispatcher_loads_cli_modules_only():
    """`quadgen COMMAND` imports its command-line module when it runs (quadgen.cli keeps the names)."""
    import importlib

    from quadgen import cli

    loaded = [entry for entry, _ in cli.COMMANDS.values() if hasattr(entry, "module")]
    assert len(loaded) >= 10
    known = {m for m, _ in KNOWN_CLI_SHAPE}
    for entry in loaded:
        assert entry.module in modules() and (is_cli(entry.module) or entry.module in known), entry.module
        assert callable(getattr(importlib.import_module(entry.module), entry.function)), entry.function


@pytest.mark.parametrize("table, current", [
    ("KNOWN_UPWARD", layer_violations), ("KNOWN_DEFERRED", deferred_violations),
    ("KNOWN_CLI_SHAPE", cli_shape_violations), ("KNOWN_CYCLES", lambda: {frozenset(c) for c in cycles()})])
def test_known_exceptions_only_shrink(table, current):
    """An entry of a KNOWN_* table that no longer occurs must be removed from it."""
    stale = globals()[table] - current()
    assert not stale, f"{table} lists what no longer occurs; remove: {sorted(map(str, stale))}"


# ------------------------------------------------------------------------- the checker checks itself


def test_the_walk_sees_deferred_relative_and_dynamic_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "quadgen"
    (pkg / "sim").mkdir(parents=True)
    (pkg / "model").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "sim" / "__init__.py").write_text("")
    (pkg / "model" / "__init__.py").write_text("")
    (pkg / "model" / "a.py").write_text("import numpy\n\ndef f():\n    from ..sim import b\n    import cvxpy\n")
    (pkg / "sim" / "b.py").write_text("from quadgen.model.a import f\nimport importlib\n"
                                      "def g():\n    return importlib.import_module('quadgen.sim.c_cli')\n")
    (pkg / "sim" / "c_cli.py").write_text("def helper():\n    pass\n\ndef run_main():\n    pass\n")
    (pkg / "sim" / "d.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                      "    from quadgen.sim import c_cli\n\ndef main():\n    pass\n")
    monkeypatch.setitem(globals(), "PACKAGE_DIR", pkg)
    modules.cache_clear()
    all_imports.cache_clear()
    try:
        assert cycles() == [["quadgen.model.a", "quadgen.sim.b"]]
        assert layer_violations() == {("quadgen.model.a", "quadgen.sim.b"), ("quadgen.sim.b", "quadgen.sim.c_cli")}
        assert deferred_violations() == {("quadgen.model.a", "quadgen.sim.b"),
                                         ("quadgen.sim.b", "quadgen.sim.c_cli")}
        assert cli_shape_violations() == {("quadgen.sim.c_cli", "helper"), ("quadgen.sim.d", "main")}
    finally:
        modules.cache_clear()
        all_imports.cache_clear()
