"""A PX4 v1.14 tree as assembled by px4-tree (``OUT/px4`` the source, ``OUT/env.sh``, ``OUT/venv``):
its version, the stock SITL build and a SITL build with quadgen's external module.

The module build goes into its own build folder (never the stock ``build/px4_sitl_default``):
CMake is (re)configured only when the folder's cache names another board or module location; the
module's object files are deleted before ninja runs so that its translation units are recompiled and
their compiler diagnostics counted every time (``warnings`` of the benchmark).
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from quadgen.codegen.paths import generated_dir, px4_app_dir

#: The PX4 module's source: px4_app/ of the checkout, or the installed package's copy.
PX4_APP = px4_app_dir()
BOARD = "px4_sitl_default"
STOCK_BUILD = Path("build") / BOARD
MODULE_NAME = "quadgen_rl"
#: The module's SITL build folder in the tree (never the stock one).
MODULE_BUILD = "sitl_qg"
MODULE_TARGET = "modules__" + MODULE_NAME
#: A ninja status line: "[12/884] Building CXX object ...".
_EDGE = re.compile(r"^\[\d+/\d+\] (.*)$")
#: A compiler diagnostic: "path:line:col: warning: text [-Wflag]" (with -Werror: "error: ... [-Werror=flag]").
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")     # PX4 compiles with -fdiagnostics-color=always
_DIAG = re.compile(r"^(?P<where>[^\s:][^:]*:\d+(?::\d+)?): (?P<kind>warning|error): (?P<text>.*)$")


class TreeError(RuntimeError):
    """The PX4 tree is missing, incomplete or its build failed; the message says what to do."""


@dataclass
class BuildResult:
    """One module build: success, the module's compiler diagnostics, where the log is."""

    ok: bool
    build_dir: Path
    log: Path
    seconds: float
    configured: bool
    warnings: list[str] = field(default_factory=list)   # diagnostics flagged -W..., also as -Werror=
    errors: list[str] = field(default_factory=list)     # the first error lines (any edge), if it failed

    def to_json(self) -> dict:
        """The build record of the benchmark JSON (no absolute paths)."""
        return {"ok": self.ok, "build_dir": self.build_dir.name, "seconds": round(self.seconds, 1),
                "configured": self.configured, "warnings": len(self.warnings),
                "warning_lines": self.warnings[:40], "errors": self.errors[:40]}


class Px4Tree:
    """``OUT`` of px4-tree: ``OUT/px4`` (PX4 source), ``OUT/env.sh`` (build environment), ``OUT/venv``."""

    def __init__(self, out: Path | str) -> None:
        self.out = Path(out).resolve()
        self.src = self.out / "px4"
        missing = [p for p in (self.src / "CMakeLists.txt", self.out / "env.sh", self.out / "venv" / "bin" / "python3")
                   if not p.exists()]
        if missing:
            raise TreeError(f"{self.out} is not a px4-tree OUT folder (missing {', '.join(str(p) for p in missing)})")
        self._env: dict[str, str] | None = None

    @property
    def stock_build(self) -> Path:
        return self.src / STOCK_BUILD

    def env(self) -> dict[str, str]:
        """The environment after ``source OUT/env.sh`` (venv on PATH, git URL redirections)."""
        if self._env is None:
            r = subprocess.run(["bash", "-c", 'source "$1" >/dev/null && env -0', "_", str(self.out / "env.sh")],
                               capture_output=True, check=False)
            if r.returncode != 0:
                raise TreeError(f"sourcing {self.out / 'env.sh'} failed: {r.stderr.decode(errors='replace')[-500:]}")
            pairs = (item.split("=", 1) for item in r.stdout.decode(errors="replace").split("\0") if "=" in item)
            self._env = dict(pairs)
        return self._env

    def version(self, build_dir: Path) -> str:
        """``git describe`` of the PX4 source the build was made from (its build_git_version.h)."""
        header = build_dir / "src" / "lib" / "version" / "build_git_version.h"
        try:
            m = re.search(r'#define PX4_GIT_TAG_STR "([^"]*)"', header.read_text())
        except OSError:
            m = None
        if not m:
            raise TreeError(f"no PX4 version in {header}: is {build_dir} a finished SITL build?")
        return m.group(1)

    def px4_binary(self, build_dir: Path) -> Path:
        exe = build_dir / "bin" / "px4"
        if not exe.is_file():
            raise TreeError(f"{exe} missing: build SITL first")
        return exe

    def _cache_value(self, build_dir: Path, key: str) -> str | None:
        try:
            text = (build_dir / "CMakeCache.txt").read_text(errors="replace")
        except OSError:
            return None
        m = re.search(rf"^{re.escape(key)}:[A-Z]+=(.*)$", text, re.M)
        return m.group(1).strip() if m else None

    @staticmethod
    def config_stamp(build_dir: Path) -> list[str]:
        """What ``build_dir`` was last configured with (board, external, cmake arguments); [] if unknown."""
        stamp = Path(build_dir) / CONFIG_STAMP
        return stamp.read_text().splitlines() if stamp.is_file() else []

    def build(self, build_dir: Path, external: Path | None, say: Callable[[str], None] = print,
              jobs: int | None = None, board: str = BOARD, cmake_args: tuple[str, ...] = ()) -> BuildResult:
        """Configure (if needed) and build ``board`` (SITL by default) in ``build_dir``, with ``external``
        as EXTERNAL_MODULES_LOCATION; ``cmake_args`` are passed at configure time (a change reconfigures),
        after :func:`module_cmake_args` when there is a module.

        Refuses to put a module into the stock build folder.
        """
        build_dir = Path(build_dir).resolve()
        if external is not None and build_dir == self.stock_build.resolve():
            raise TreeError(f"{build_dir} is the stock SITL build: give the module build its own folder")
        build_dir.mkdir(parents=True, exist_ok=True)
        if external is not None:
            cmake_args = (*module_cmake_args(), *cmake_args)
        log = build_dir / "quadgen-px4-build.log"
        ext = str(Path(external).resolve()) if external is not None else ""
        env = self.env()
        t0 = time.monotonic()
        configured = False
        with open(log, "w") as logf:
            stamp = build_dir / CONFIG_STAMP
            want = "\n".join([board, ext, *cmake_args])
            have = stamp.read_text() if stamp.is_file() else None
            if (not (build_dir / "build.ninja").exists() or self._cache_value(build_dir, "CONFIG") != board
                    or (self._cache_value(build_dir, "EXTERNAL_MODULES_LOCATION") or "") != ext
                    or (have is not None and have != want) or (have is None and cmake_args)):
                say(f"configuring {build_dir.name} ({board}, EXTERNAL_MODULES_LOCATION={ext or 'none'})")
                cmd = ["cmake", "-S", str(self.src), "-B", str(build_dir), "-G", "Ninja", f"-DCONFIG={board}",
                       f"-DEXTERNAL_MODULES_LOCATION={ext}",
                       f"-DPYTHON_EXECUTABLE={self.out / 'venv' / 'bin' / 'python3'}", *cmake_args]
                rc, text = _run_logged(cmd, env, logf)
                configured = True
                if rc != 0:
                    return BuildResult(False, build_dir, log, time.monotonic() - t0, configured,
                                       errors=_cmake_errors(text))
                stamp.write_text(want)
            if external is not None:
                for obj in build_dir.glob(f"external_modules/**/{MODULE_TARGET}.dir/**/*.o"):
                    obj.unlink()           # recompile the module: its diagnostics are counted every build
            say(f"ninja -C {build_dir.name}")
            cmd = ["ninja", "-C", str(build_dir)] + (["-j", str(jobs)] if jobs else [])
            rc, text = _run_logged(cmd, env, logf)
        warnings, errors = count_diagnostics(text, MODULE_NAME)
        if rc != 0 and not errors:
            errors = [line for line in text.splitlines() if "FAILED:" in line or "error" in line.lower()][:20]
        return BuildResult(rc == 0, build_dir, log, time.monotonic() - t0, configured, warnings, errors)


def module_cmake_args() -> tuple[str, ...]:
    """The configure arguments of a build with quadgen's module: the generated C it compiles, ``c/`` of
    :func:`~quadgen.codegen.paths.generated_dir` (the checkout's, the installed package's or
    ``QUADGEN_GENERATED_DIR``'s), as the module CMakeLists' ``QUADGEN_GENERATED_DIR``, whose own default
    (``generated/c`` beside px4_app/) exists in a source checkout only."""
    return (f"-DQUADGEN_GENERATED_DIR={(generated_dir() / 'c').resolve()}",)


#: The file in a build folder that records what it was configured with (board, external, cmake arguments).
CONFIG_STAMP = "quadgen-px4-config"
#: The files an exported C set (``quadgen export --out DIR``) must hold for the module to build from it.
EXPORTED_C = ("quadgen_controller.c", "quadgen_actor.c", "quadgen_autopilot.c", "quadgen_modes.c",
              "quadgen_px4_params.h")


def generated_args(generated_c: Path | None) -> tuple[str, ...]:
    """The configure argument that makes the module compile ``generated_c`` (an exported C set, e.g. an
    agent trained for one vehicle) instead of the package's generated/c; () for None.  It comes after
    :func:`module_cmake_args`, so it wins.  TreeError when the folder is not such a set."""
    if generated_c is None:
        return ()
    missing = [f for f in EXPORTED_C if not (Path(generated_c) / f).is_file()]
    if missing:
        raise TreeError(f"{generated_c} is not an exported C set (missing {', '.join(missing)}): write one with "
                        "`quadgen export CHECKPOINT --out DIR`")
    return (f"-DQUADGEN_GENERATED_DIR={Path(generated_c).resolve()}",)


def built_from(cmake_args: tuple[str, ...]) -> str | None:
    """The C folder a module build with these configure arguments compiles (the last
    QUADGEN_GENERATED_DIR wins, as in CMake); None when they name none."""
    dirs = [a.split("=", 1)[1] for a in cmake_args if a.startswith("-DQUADGEN_GENERATED_DIR=")]
    return dirs[-1] if dirs else None


def _run_logged(cmd: list[str], env: dict[str, str], logf) -> tuple[int, str]:
    logf.write("$ " + " ".join(cmd) + "\n")
    logf.flush()
    r = subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                       check=False)
    text = r.stdout.decode("utf-8", "replace")
    logf.write(text)
    logf.flush()
    return r.returncode, text


def _cmake_errors(text: str) -> list[str]:
    out: list[str] = []
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("CMake Error"):
            out += [ln.strip() for ln in lines[i:i + 5] if ln.strip()]
    return out[:40]


def count_diagnostics(ninja_output: str, module: str) -> tuple[list[str], list[str]]:
    """Compiler diagnostics of the build edges that compile ``module`` (ninja prints each edge's
    output after its ``[k/N] description`` line), and every error line of the whole build.

    Returns (warnings, errors): a warning is a ``warning:`` line, or an ``error:`` line carrying a
    ``-Werror=`` flag (PX4 builds with -Werror, so its warnings fail the build as errors).
    """
    warnings: list[str] = []
    errors: list[str] = []
    in_module = False
    for line in _ANSI.sub("", ninja_output).splitlines():
        m = _EDGE.match(line)
        if m:
            in_module = module in m.group(1)
            continue
        d = _DIAG.match(line.strip())
        if not d:
            if line.startswith("FAILED:"):
                errors.append(line.strip())
            continue
        text = f"{os.path.basename(d.group('where'))}: {d.group('kind')}: {d.group('text')}"
        promoted = d.group("kind") == "error" and "[-Werror=" in d.group("text")
        if d.group("kind") == "error":
            errors.append(text)
        if in_module and (d.group("kind") == "warning" or promoted):
            warnings.append(text)
    return warnings, errors
