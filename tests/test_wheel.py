"""The built wheel is a self-contained package: installed into a fresh virtual environment (its
dependencies from this environment's site-packages, nothing from the network) and run from an empty
folder, the commands work without the source checkout.

The wheel is built from a copy of the package sources (``pip wheel --no-deps --no-build-isolation``:
setuptools and wheel of this environment, offline), so the checkout's ``build/`` is not touched.
About 30 s; skipped, with the reason, where the wheel tooling is missing.
"""

from __future__ import annotations

import filecmp
import importlib.util
import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

import pytest

from quadgen.codegen.paths import TREES

ROOT = Path(__file__).resolve().parents[1]
#: What the wheel is built from (the package, its metadata and the trees setup.py copies into it).
SOURCES = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "quadgen", *TREES)


def _wheel_tooling() -> bool:
    """pip and setuptools with a ``bdist_wheel`` (setuptools' own since 70.1, else the wheel package);
    read from the installed metadata (importing setuptools here would replace distutils under pytest)."""
    try:
        setuptools = tuple(int(x) for x in metadata.version("setuptools").split(".")[:2])
        metadata.version("pip")
    except (metadata.PackageNotFoundError, ValueError):
        return False
    return setuptools >= (70, 1) or importlib.util.find_spec("wheel") is not None


pytestmark = pytest.mark.skipif(not _wheel_tooling(), reason="building the wheel offline needs pip and setuptools "
                                                              "(70.1 or later, or the wheel package) here")


def _run(args: list[str], cwd: Path, env: dict[str, str] | None = None, timeout: float = 180) -> str:
    res = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{' '.join(map(str, args))} exited {res.returncode}:\n{res.stdout[-1500:]}\n" \
                                f"{res.stderr[-3000:]}"
    return res.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict[str, Path]:
    """The wheel built and installed into a fresh venv; its python, its ``quadgen`` and an empty folder."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
        else:
            shutil.copy2(path, src / name)
    dist = tmp / "dist"
    _run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation", "--no-index",
          "-q", "-w", str(dist)], cwd=tmp)
    (wheel,) = dist.glob("quadgen-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp)
    python = venv / "bin" / "python"
    purelib = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        cwd=tmp).strip())
    # the dependencies (torch, casadi, ...) from this environment, after the venv's own site-packages
    deps = [*site.getsitepackages(), sysconfig.get_paths()["purelib"]]
    (purelib / "_quadgen_test_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
          str(wheel)], cwd=tmp)
    empty = tmp / "empty"
    empty.mkdir()
    return {"python": python, "quadgen": venv / "bin" / "quadgen", "empty": empty, "purelib": purelib}


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "QUADGEN_GENERATED_DIR", "VIRTUAL_ENV")}
    env["MPLBACKEND"] = "Agg"
    return env


def test_the_installed_package_is_not_the_checkout(installed):
    out = _run([str(installed["python"]), "-c",
                "import quadgen, quadgen.codegen.paths as p, quadgen.rl.config as c\n"
                "print(quadgen.__file__); print(p.CHECKOUT); print(p.generated_dir()); print(p.templates_dir())\n"
                "print(sorted(c.shipped_configs()))"], cwd=installed["empty"], env=_env())
    file, checkout, generated, templates, configs = out.strip().splitlines()
    package = installed["purelib"] / "quadgen"
    assert Path(file).parent == package and checkout == "False"
    assert Path(generated) == package / "_generated" and Path(templates) == package / "_templates"
    assert "fast" in configs and (package / "py.typed").is_file() and (package / "_firmware" / "link.ld").is_file()


def test_the_px4_module_source_is_in_the_package(installed):
    """px4_app/ is in the wheel, byte for byte, `quadgen px4` builds it from there and tells its CMake the
    package's generated C (whose files the module compiles are there too)."""
    out = _run([str(installed["python"]), "-c",
                "import quadgen.px4.tree as t\nprint(t.PX4_APP); print(t.module_cmake_args()[0])"],
               cwd=installed["empty"], env=_env())
    app, generated = out.strip().splitlines()
    package = installed["purelib"] / "quadgen"
    assert Path(app) == package / "_px4_app" and (package / "_px4_app/src/modules/quadgen_rl/QuadgenRl.cpp").is_file()
    files = sorted(str(p.relative_to(ROOT / "px4_app")) for p in (ROOT / "px4_app").rglob("*") if p.is_file())
    assert files == sorted(str(p.relative_to(Path(app))) for p in Path(app).rglob("*") if p.is_file())
    _, mismatch, errors = filecmp.cmpfiles(ROOT / "px4_app", app, files, shallow=False)
    assert not mismatch and not errors
    assert generated == f"-DQUADGEN_GENERATED_DIR={package / '_generated' / 'c'}"
    cmake = (Path(app) / "src" / "modules" / "quadgen_rl" / "CMakeLists.txt").read_text()
    compiled = re.findall(r"\$\{QUADGEN_GENERATED_DIR\}/(\w+\.c)\b", cmake)
    assert compiled and all((package / "_generated" / "c" / name).is_file() for name in compiled), compiled


def test_version(installed):
    for args in ([str(installed["quadgen"]), "--version"], [str(installed["python"]), "-m", "quadgen", "--version"]):
        assert _run(args, cwd=installed["empty"], env=_env()).strip() == "quadgen 0.1.0"


def test_selfcheck_simulate_linearize(installed):
    q, cwd = str(installed["quadgen"]), installed["empty"]
    assert "hover" in _run([q, "selfcheck"], cwd, _env()).lower()
    out = _run([q, "simulate", "--out", "sim"], cwd, _env())
    assert "RMSE" in out and (cwd / "sim" / "timeseries.csv").is_file()
    assert "spectral radius" in _run([q, "linearize"], cwd, _env())


def test_codegen_out_renders_the_committed_tree(installed):
    q, cwd = str(installed["quadgen"]), installed["empty"]
    _run([q, "codegen", "--out", "gen"], cwd, _env())
    files = sorted(p.relative_to(ROOT / "generated") for p in (ROOT / "generated").rglob("*") if p.is_file())
    assert files and sorted(p.relative_to(cwd / "gen") for p in (cwd / "gen").rglob("*") if p.is_file()) == files
    _, mismatch, errors = filecmp.cmpfiles(ROOT / "generated", cwd / "gen", [str(f) for f in files], shallow=False)
    assert not mismatch and not errors
    assert "up to date" in _run([q, "codegen", "--check"], cwd, _env())  # the installed copy
    res = subprocess.run([q, "codegen"], cwd=cwd, env=_env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "installed package" in res.stderr  # never rewritten in place


def test_export_out_and_gymnasium(installed):
    q, python, cwd = str(installed["quadgen"]), str(installed["python"]), installed["empty"]
    _run([q, "export", "--out", "exp"], cwd, _env())
    assert (cwd / "exp" / "quadgen_actor.c").is_file() and (cwd / "exp" / "quadgen_autopilot.c").is_file()
    out = _run([python, "-c", "import sys, gymnasium\n"
                "assert 'quadgen' not in sys.modules\n"
                "env = gymnasium.make('quadgen:quadgen/GainTuning-v0'); print(env.reset(seed=0)[0].shape)"],
               cwd, _env())
    assert out.strip() == "(12,)"
