"""bench/ is the top rank of the layer order (docs/architecture.md, "bench: the top rank").

bench/ keeps benchmarks and studies only: scripts run as ``.venv/bin/python bench/X.py`` and their helpers
(``bench/_*.py``).  Every import of every ``bench/**/*.py`` is read with :mod:`ast`, those inside functions
included, and so are ``importlib.import_module`` calls with a literal name; imports under
``if TYPE_CHECKING:`` are not (the walk of tests/test_layers.py, whose helpers this reuses).  The rules:

- nothing in ``quadgen`` imports bench;
- bench imports from ``quadgen`` only the modules of :data:`BENCH_API`, its public entry points, and no
  private name (a leading underscore) of them;
- a name a package of ``quadgen`` exports (its ``__init__`` imports it into ``__all__``) is imported from
  the package, not from the module behind it;
- bench's own modules form no import cycle;
- every entry of :data:`BENCH_API` is imported by some bench file (the set can only shrink), is public,
  and is no command-line module but the dispatcher: a bench script runs a command through
  ``quadgen.cli.main`` (a command-line module is never a library, tests/test_layers.py).

Besides: no test edits ``sys.path`` to import bench or quadgen (a test loads a bench file by its path,
:func:`tests.bench_loader.bench_module`); the files that still do are named in :data:`KNOWN_SYS_PATH`,
which can only shrink.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from tests.bench_loader import BENCH_DIR, bench_module
from tests.test_layers import TOP_CLI, _resolve, _type_checking_only, all_imports, is_cli, modules

ROOT = BENCH_DIR.parent
TESTS_DIR = ROOT / "tests"

#: The quadgen modules bench may import: the entry points its benchmarks and studies run.  A package
#: where the package exports what bench needs, else the module that is the name's one home.
BENCH_API: frozenset[str] = frozenset({
    "quadgen", "quadgen.cli",
    "quadgen.io.atomic", "quadgen.io.jsonout",
    "quadgen.model", "quadgen.model.layout", "quadgen.model.params", "quadgen.model.vehicle_file",
    "quadgen.codegen.actor_arrays", "quadgen.codegen.actor_quant", "quadgen.codegen.cbuild", "quadgen.codegen.render",
    "quadgen.sim.reference.angles", "quadgen.sim.reference.step_study", "quadgen.sim.reference.trajectories",
    "quadgen.sim.conditions.changes",
    "quadgen.sim.conditions.disturbances", "quadgen.sim.conditions.gains_file", "quadgen.sim.conditions.plant_params",
    "quadgen.sim.conditions.scenario_config", "quadgen.sim.conditions.scenario_files",
    "quadgen.sim.conditions.scenarios",
    "quadgen.sim.engine.attitude", "quadgen.sim.engine.backend", "quadgen.sim.engine.divergence",
    "quadgen.sim.engine.flight",
    "quadgen.sim.engine.flight_loop", "quadgen.sim.engine.runner",
    "quadgen.sim.learning.env", "quadgen.sim.scoring.metrics", "quadgen.sim.scoring.px4_figures",
    "quadgen.rl", "quadgen.rl.batched_eval", "quadgen.rl.checkpoint", "quadgen.rl.denormals", "quadgen.rl.evaluate",
    "quadgen.rl.selection", "quadgen.rl.shipped", "quadgen.rl.training_task",
    "quadgen.analysis.action_box", "quadgen.analysis.certify", "quadgen.analysis.margins",
    "quadgen.analysis.motor_lag", "quadgen.analysis.noise_gain", "quadgen.analysis.trim",
    "quadgen.deploy.envelope", "quadgen.deploy.export", "quadgen.deploy.sitl",
    "quadgen.logs.identify_report", "quadgen.logs.reader", "quadgen.logs.segments",
    "quadgen.robustness.matrix", "quadgen.robustness.report", "quadgen.robustness.runner",
    "quadgen.robustness.static_opt",
    "quadgen.sweep", "quadgen.sweep.records", "quadgen.sweep.runner",
    "quadgen.px4.cells", "quadgen.px4.matrix_run", "quadgen.px4.record", "quadgen.px4.sitl_compare",
    "quadgen.px4.ulog_metrics",
})

#: Test files that still put bench/ on ``sys.path`` (each to load its bench file with
#: :func:`tests.bench_loader.bench_module` instead); an entry that no longer does must go.
KNOWN_SYS_PATH: frozenset[str] = frozenset()


@dataclass(frozen=True)
class BenchImport:
    """One import statement (or ``import_module`` call) of a bench file."""

    source: str  # the importing bench module ("flight_time", "_results")
    written: str  # the dotted name imported, as written ("quadgen.rl.checkpoint.load_actor", "_results")
    module: str  # the module named (that of a ``from M import n``, else ``written``)
    target: str  # the quadgen module it resolves to, the bench module, or a third-party top-level name
    line: int

    @property
    def internal(self) -> bool:
        """An import of quadgen."""
        return self.written == "quadgen" or self.written.startswith("quadgen.")

    def __str__(self) -> str:
        return f"bench {self.source}:{self.line} imports {self.written}"


def bench_modules(bench_dir: Path = BENCH_DIR) -> dict[str, Path]:
    """Every Python file of bench/ by the module name it has with bench/ on ``sys.path``."""
    return {".".join(p.relative_to(bench_dir).with_suffix("").parts): p for p in sorted(bench_dir.rglob("*.py"))}


def _written_names(tree: ast.Module) -> Iterator[tuple[str, str, ast.AST]]:
    """(dotted name as written, module named, node) of every import of ``tree`` that runs."""
    annotations_only = _type_checking_only(tree)
    for node in ast.walk(tree):
        if id(node) in annotations_only:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, alias.name, node
        elif isinstance(node, ast.ImportFrom):
            module = "." * node.level + (node.module or "")
            if module != "__future__":
                for alias in node.names:
                    yield f"{module}.{alias.name}", module, node
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None))
              == "import_module" and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            yield node.args[0].value, node.args[0].value, node


def bench_imports(bench_dir: Path = BENCH_DIR) -> list[BenchImport]:
    """Every import of every bench file: quadgen names resolved to modules, bench's own by module name,
    others by top-level name."""
    own = bench_modules(bench_dir)
    exported = set(package_exports().values())
    found: list[BenchImport] = []
    for name, path in own.items():
        for written, module, node in _written_names(ast.parse(path.read_text(), filename=str(path))):
            if written in exported:  # ``from quadgen.rl import train``: the package's function, not its module
                target = module
            elif written == "quadgen" or written.startswith("quadgen."):
                target = _resolve(written)
            else:
                target = next((m for m in (written, module) if m in own), written.split(".")[0])
            found.append(BenchImport(name, written, module, target, node.lineno))
    return found


def _all_names(tree: ast.Module) -> set[str] | None:
    """A module's ``__all__`` (None where it has none)."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return set(ast.literal_eval(node.value))
    return None


@cache
def package_exports() -> dict[tuple[str, str], str]:
    """(module, name) -> ``package.name``: what a package's ``__init__`` imports from its own modules
    and exports (in its ``__all__``, where it has one)."""
    out: dict[tuple[str, str], str] = {}
    for package, path in modules().items():
        if path.name != "__init__.py":
            continue
        tree = ast.parse(path.read_text())
        exported = _all_names(tree)
        for node in tree.body:
            if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").startswith(package + "."):
                for alias in node.names:
                    public = alias.asname or alias.name
                    if exported is None or public in exported:
                        out[(node.module, alias.name)] = f"{package}.{public}"
    return out


def cycles(graph: dict[str, set[str]]) -> set[frozenset[str]]:
    """The import cycles of ``graph`` (module -> modules it imports), each as its set of modules."""
    def reach(start: str) -> set[str]:
        seen: set[str] = set()
        todo = list(graph.get(start, ()))
        while todo:
            v = todo.pop()
            if v not in seen:
                seen.add(v)
                todo.extend(graph.get(v, ()))
        return seen

    reached = {v: reach(v) for v in graph}
    return {frozenset({v} | {w for w in reached[v] if v in reached[w]}) for v in graph if v in reached[v]}


def bench_graph(bench_dir: Path = BENCH_DIR) -> dict[str, set[str]]:
    """bench module -> the bench modules it imports."""
    own = bench_modules(bench_dir)
    graph: dict[str, set[str]] = {m: set() for m in own}
    for imp in bench_imports(bench_dir):
        if imp.target in own and imp.target != imp.source:
            graph[imp.source].add(imp.target)
    return graph


def private_imports(imports: list[BenchImport]) -> list[BenchImport]:
    """Imports of quadgen that name a private module or name (a part with a leading underscore)."""
    return [i for i in imports if i.internal and any(part.startswith("_") for part in i.written.split(".")[1:])]


def unexported_imports(imports: list[BenchImport]) -> list[tuple[BenchImport, str]]:
    """Imports of a name from the module behind the package that exports it, with the package's name."""
    exports = package_exports()
    return [(i, exports[(i.module, i.written.rpartition(".")[2])]) for i in imports
            if i.internal and (i.module, i.written.rpartition(".")[2]) in exports]


def sys_path_edits(path: Path) -> list[int]:
    """Lines of ``path`` that change ``sys.path`` (a call of one of its methods, an assignment to it)."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and ast.unparse(node.func.value) == "sys.path"
                and node.func.attr in ("insert", "append", "extend", "remove", "pop", "clear")):
            lines.append(node.lineno)
        elif isinstance(node, ast.Assign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(ast.unparse(t).startswith("sys.path") for t in targets):
                lines.append(node.lineno)
    return lines


# ----------------------------------------------------------------------------------------- tests


def test_quadgen_never_imports_bench():
    own = set(bench_modules()) | {"bench"}
    bad = [str(i) for i in all_imports() if i.target in own]
    assert not bad, "quadgen imports bench (bench is the top rank, docs/architecture.md):\n" + "\n".join(bad)


def test_bench_imports_only_its_api():
    bad = [f"{i} (module {i.target})" for i in bench_imports() if i.internal and i.target not in BENCH_API]
    assert not bad, ("bench imports quadgen modules outside BENCH_API (use a public entry point, or name the "
                     "module in tests/test_bench_layers.BENCH_API and docs/architecture.md):\n" + "\n".join(bad))


def test_bench_imports_no_private_name():
    bad = [str(i) for i in private_imports(bench_imports())]
    assert not bad, "bench imports private names of quadgen (make them public in their home):\n" + "\n".join(bad)


def test_bench_imports_what_a_package_exports_from_the_package():
    bad = [f"{i}: import {public.rpartition('.')[2]} from {public.rpartition('.')[0]}"
           for i, public in unexported_imports(bench_imports())]
    assert not bad, "bench imports a package's export from the module behind it:\n" + "\n".join(bad)


def test_no_import_cycle_among_bench_modules():
    found = cycles(bench_graph())
    assert not found, "import cycles in bench/:\n" + "\n".join(" <-> ".join(sorted(c)) for c in found)


def test_bench_api_only_shrinks():
    """An entry of BENCH_API that no bench file imports must be removed from it."""
    used = {i.target for i in bench_imports() if i.internal}
    stale = sorted(BENCH_API - used)
    assert not stale, f"BENCH_API names modules bench no longer imports; remove: {stale}"


def test_bench_api_is_public_entry_points():
    known = modules()
    missing = sorted(m for m in BENCH_API if m not in known)
    private = sorted(m for m in BENCH_API if any(part.startswith("_") for part in m.split(".")))
    commands = sorted(m for m in BENCH_API if is_cli(m) and m != TOP_CLI)
    assert not missing, f"BENCH_API names no module of quadgen: {missing}"
    assert not private, f"BENCH_API names private modules: {private}"
    assert not commands, f"BENCH_API names command-line modules (run the command through {TOP_CLI}.main): {commands}"


def test_no_test_edits_sys_path():
    """Tests import quadgen as installed and load bench files by path (tests/bench_loader.py)."""
    found = {p.relative_to(ROOT).as_posix(): lines for p in sorted(TESTS_DIR.rglob("*.py"))
             if (lines := sys_path_edits(p))}
    new = [f"{f}:{lines}" for f, lines in found.items() if f not in KNOWN_SYS_PATH]
    stale = sorted(KNOWN_SYS_PATH - set(found))
    assert not new, "tests that change sys.path (load bench files with tests.bench_loader.bench_module):\n" + \
        "\n".join(new)
    assert not stale, f"KNOWN_SYS_PATH lists files that no longer change sys.path; remove: {stale}"


def test_the_bench_loader_loads_by_path():
    before = list(sys.path)
    results = bench_module("_results")
    assert sys.path == before
    assert Path(results.__file__).resolve() == BENCH_DIR / "_results.py" and bench_module("_results") is results


# ------------------------------------------------------------------------- the checker checks itself


def test_the_walk_sees_deferred_dynamic_private_and_cyclic_imports(tmp_path):
    (tmp_path / "a.py").write_text("import b\n\ndef f():\n    from quadgen.robustness.runner import fly_group\n")
    (tmp_path / "b.py").write_text(
        "import importlib\nfrom typing import TYPE_CHECKING\nimport a\nfrom quadgen.model.params import load_params\n"
        "from quadgen.sim.engine import _nothing\nif TYPE_CHECKING:\n    import quadgen.cli\n"
        "def g():\n    return importlib.import_module('quadgen.rl.checkpoint')\n")
    (tmp_path / "c.py").write_text("import b\nimport numpy\nfrom quadgen.rl import train\n")
    imports = bench_imports(tmp_path)
    quadgen_targets = {(i.source, i.target) for i in imports if i.internal}
    assert quadgen_targets == {("a", "quadgen.robustness.runner"), ("b", "quadgen.model.params"),
                               ("b", "quadgen.sim.engine"), ("b", "quadgen.rl.checkpoint"), ("c", "quadgen.rl")}
    assert {(i.source, i.target) for i in imports if not i.internal} >= {("c", "numpy"), ("c", "b"), ("a", "b")}
    assert cycles(bench_graph(tmp_path)) == {frozenset({"a", "b"})}
    assert [i.written for i in private_imports(imports)] == ["quadgen.sim.engine._nothing"]
    assert [(i.written, public) for i, public in unexported_imports(imports)] == \
        [("quadgen.model.params.load_params", "quadgen.model.load_params")]
