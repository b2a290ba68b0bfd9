"""The trees beside the package (docs/architecture.md, "Packaging"): ``setup.py`` copies and ``MANIFEST.in``
grafts exactly :data:`quadgen.codegen.paths.TREES`; the PX4 module's source (``px4_app/``) is found through
:func:`quadgen.codegen.paths.px4_app_dir` only, and a PX4 build with the module is told the generated C of
:func:`quadgen.codegen.paths.generated_dir` (the CMakeLists' own default is the checkout's ``generated/c``).

The installed wheel itself: tests/test_wheel.py.
"""

from __future__ import annotations

import ast
import os
import stat
import sys
from pathlib import Path

import pytest

from quadgen.codegen import paths
from quadgen.px4 import tree

ROOT = Path(__file__).resolve().parents[1]


def test_setup_and_manifest_ship_every_tree():
    setup = ast.parse((ROOT / "setup.py").read_text())
    (copied,) = [ast.literal_eval(node.value) for node in setup.body if isinstance(node, ast.Assign)
                 and any(isinstance(t, ast.Name) and t.id == "TREES" for t in node.targets)]
    assert tuple(copied) == paths.TREES
    grafted = [line.split()[1] for line in (ROOT / "MANIFEST.in").read_text().splitlines()
               if line.startswith("graft ")]
    assert sorted(grafted) == sorted(paths.TREES)
    assert all((ROOT / name).is_dir() for name in paths.TREES)


def test_the_px4_module_source_has_one_home():
    assert paths.CHECKOUT and paths.px4_app_dir() == ROOT / "px4_app" == tree.PX4_APP
    assert (tree.PX4_APP / "src" / "modules" / tree.MODULE_NAME / "CMakeLists.txt").is_file()
    built_elsewhere = []
    for path in sorted((ROOT / "quadgen").rglob("*.py")):
        if path.name == "paths.py" and path.parent.name == "codegen":
            continue
        built_elsewhere += [f"{path.relative_to(ROOT)}:{node.lineno}" for node in ast.walk(ast.parse(path.read_text()))
                            if isinstance(node, ast.Constant) and node.value == "px4_app"]
    assert not built_elsewhere, f"px4_app paths built outside quadgen.codegen.paths.px4_app_dir: {built_elsewhere}"


def test_the_module_build_is_told_the_generated_c(monkeypatch, tmp_path):
    assert tree.module_cmake_args() == (f"-DQUADGEN_GENERATED_DIR={(ROOT / 'generated' / 'c').resolve()}",)
    monkeypatch.setenv("QUADGEN_GENERATED_DIR", str(tmp_path))
    assert tree.module_cmake_args() == (f"-DQUADGEN_GENERATED_DIR={tmp_path.resolve() / 'c'}",)


def _fake_px4_tree(out: Path) -> Path:
    """A px4-tree OUT folder whose ``cmake`` records its arguments (and writes the cache the build reads)
    and whose ``ninja`` does nothing; the file of recorded configure lines."""
    (out / "px4").mkdir(parents=True)
    (out / "px4" / "CMakeLists.txt").write_text("")
    (out / "venv" / "bin").mkdir(parents=True)
    (out / "venv" / "bin" / "python3").write_text("")
    fake, calls = out / "fakebin", out / "cmake_calls.txt"
    fake.mkdir()
    (fake / "cmake").write_text(
        f"#!{sys.executable}\nimport sys\nfrom pathlib import Path\nargs = sys.argv[1:]\n"
        f"with open({str(calls)!r}, 'a') as f:\n    f.write(' '.join(args) + '\\n')\n"
        "build = Path(args[args.index('-B') + 1])\n(build / 'build.ninja').write_text('')\n"
        "d = dict(a[2:].split('=', 1) for a in args if a.startswith('-D'))\n"
        "(build / 'CMakeCache.txt').write_text(f\"CONFIG:STRING={d['CONFIG']}\\n\"\n"
        "    f\"EXTERNAL_MODULES_LOCATION:PATH={d['EXTERNAL_MODULES_LOCATION']}\\n\")\n")
    (fake / "ninja").write_text("#!/bin/sh\nexit 0\n")
    for tool in ("cmake", "ninja"):
        (fake / tool).chmod((fake / tool).stat().st_mode | stat.S_IXUSR)
    (out / "env.sh").write_text(f'export PATH="{fake}:$PATH"\n')
    return calls


@pytest.mark.skipif(os.name != "posix", reason="the fake px4-tree is a POSIX shell environment")
def test_a_module_build_configures_with_the_generated_c(monkeypatch, tmp_path):
    """The module's build folder is configured with QUADGEN_GENERATED_DIR (a changed tree reconfigures);
    the stock build without it."""
    monkeypatch.delenv("QUADGEN_GENERATED_DIR", raising=False)
    calls = _fake_px4_tree(tmp_path / "out")
    px4 = tree.Px4Tree(tmp_path / "out")
    build = tmp_path / "out" / "px4" / "build" / tree.MODULE_BUILD
    quiet = lambda s: None  # noqa: E731
    assert px4.build(build, tree.PX4_APP, say=quiet).ok
    assert px4.build(build, tree.PX4_APP, say=quiet).ok          # configured already: not again
    monkeypatch.setenv("QUADGEN_GENERATED_DIR", str(tmp_path / "other"))
    assert px4.build(build, tree.PX4_APP, say=quiet).ok          # another generated tree: reconfigured
    assert px4.build(tmp_path / "stock", None, say=quiet).ok
    lines = calls.read_text().splitlines()
    assert len(lines) == 3
    assert f"-DEXTERNAL_MODULES_LOCATION={tree.PX4_APP}" in lines[0].split()
    assert f"-DQUADGEN_GENERATED_DIR={(ROOT / 'generated' / 'c').resolve()}" in lines[0].split()
    assert f"-DQUADGEN_GENERATED_DIR={(tmp_path / 'other' / 'c').resolve()}" in lines[1].split()
    assert "QUADGEN_GENERATED_DIR" not in lines[2]


def test_every_shipped_data_file_is_package_data():
    """Each file git tracks under quadgen/data matches a package-data pattern of pyproject.toml (a data
    folder added without its pattern would be missing from the wheel)."""
    import fnmatch
    import subprocess
    import tomllib

    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["quadgen"]
    tracked = subprocess.run(["git", "-C", str(ROOT), "ls-files", "quadgen/data"], capture_output=True, text=True,
                             check=True).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout")
    data = [p.removeprefix("quadgen/") for p in tracked if not p.endswith(".py")]

    def ships(path: str, pattern: str) -> bool:  # setuptools' glob: a * never crosses a folder
        parts, pats = path.split("/"), pattern.split("/")
        return len(parts) == len(pats) and all(fnmatch.fnmatchcase(a, b) for a, b in zip(parts, pats, strict=True))

    missing = [p for p in data if not any(ships(p, pat) for pat in patterns)]
    assert not missing, f"quadgen/data files no package-data pattern ships: {missing}"
