"""Fast start: ``quadgen --help``, every ``quadgen COMMAND --help``, ``--version`` and input errors
import none of the heavy libraries (torch, gymnasium, Ray, matplotlib, cvxpy, python-control, scipy,
...): each is imported inside the functions that use it (tests/test_layers.py, DEFERRED_OK), and the
classes that subclass one (the networks, the gymnasium environments) are defined on first use.

Checked by what is *not* in ``sys.modules`` of a fresh interpreter after the commands ran, not by a
timing (0.3-0.6 s each on this machine, against 2-8 s before).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from quadgen import cli

ROOT = Path(__file__).resolve().parents[1]

#: Third-party packages no help, version or input error may import (each costs 0.1 s to seconds).
HEAVY = ("torch", "gymnasium", "ray", "optuna", "matplotlib", "cvxpy", "control", "scipy", "cma", "tensorboard",
         "pyulog", "pymavlink")

#: Runs ``quadgen.cli.main(argv)`` for each argv of the JSON list argv[1], in this one interpreter, and
#: prints per argv its exit status and the heavy packages imported so far.
_PROBE = r"""
import contextlib, io, json, sys
from quadgen.cli import main
heavy, found = json.loads(sys.argv[1]), {}
for argv in json.loads(sys.argv[2]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
    found[" ".join(argv)] = {"rc": rc, "heavy": [h for h in heavy if h in sys.modules],
                             "stderr": err.getvalue()[-300:]}
print(json.dumps(found))
"""


def _run(argvs: list[list[str]], cwd: Path) -> dict[str, dict]:
    res = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(HEAVY), json.dumps(argvs)], cwd=cwd,
                         capture_output=True, text=True, timeout=120, env=_env())
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT)  # the checkout's quadgen, whatever the working folder
    return env


def _first_heavy(found: dict[str, dict]) -> list[str]:
    """``argv: packages`` for each call after which a heavy package was first seen."""
    seen: set[str] = set()
    lines = []
    for argv, res in found.items():
        new = [h for h in res["heavy"] if h not in seen]
        if new:
            lines.append(f"quadgen {argv}: {', '.join(new)}")
            seen.update(new)
    return lines


def test_help_and_version_import_no_heavy_package(tmp_path):
    argvs = [["--help"], ["--version"], []] + [[name, "--help"] for name in cli.COMMANDS]
    found = _run(argvs, tmp_path)
    assert not _first_heavy(found), "imported by a help or --version:\n" + "\n".join(_first_heavy(found))
    assert {argv: res["rc"] for argv, res in found.items()} == {
        **{" ".join(a): 0 for a in argvs if a}, "": 2}, found


#: Bad input of the commands: each is one line and exit status 2, before any heavy import.
BAD_INPUT = [
    ["nosuchcommand"],
    ["selfcheck", "--params", "missing.toml"],
    ["codegen", "--params", "missing.toml"],
    ["simulate", "--scenario", "nosuch"],
    ["simulate", "--gains", "missing.toml"],
    ["train", "--config", "missing.toml"],
    ["train", "--scenario", "nosuch"],
    ["train", "--episodes", "-1"],
    ["evaluate", "missing.pt"],
    ["evaluate", "--scenario", "nosuch"],
    ["export", "missing.pt"],
    ["sitl", "missing.pt"],
    ["optimize-gains", "--scenario", "nosuch"],
    ["linearize", "--params", "missing.toml"],
    ["certify", "--params", "missing.toml"],
    ["robustness", "--conditions", "nosuch"],
    ["sweep", "missing.toml"],
    ["log", "missing.ulg"],
    ["replay", "missing.ulg"],
    ["identify", "missing.ulg"],
    ["px4", "--mission", "nosuch"],
]


def test_input_errors_import_no_heavy_package(tmp_path):
    found = _run(BAD_INPUT, tmp_path)
    assert not _first_heavy(found), "imported before an input error:\n" + "\n".join(_first_heavy(found))
    wrong = {argv: res for argv, res in found.items() if res["rc"] != 2}
    assert not wrong, wrong
    assert list(tmp_path.iterdir()) == [], "an input error wrote into the working folder"


def test_command_modules_import_no_heavy_package():
    """Every command's module (what its parser and its library need at import) and the packages
    whose classes subclass a heavy library's."""
    modules = sorted({entry.module for entry, _ in cli.COMMANDS.values() if hasattr(entry, "module")})
    code = ("import json, sys\nimport quadgen, quadgen.rl, quadgen.sim.learning.env, quadgen.rl.networks\n"
            f"for m in {modules!r}:\n    __import__(m)\n"
            f"print(json.dumps([h for h in {HEAVY!r} if h in sys.modules]))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=_env())
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout.strip().splitlines()[-1]) == []


@pytest.mark.parametrize("code, loads", [
    ("from quadgen.rl import Actor; Actor([0.0] * 12, [1.0] * 12)", "torch"),
    ("from quadgen.rl.networks import Critic; import pickle, quadgen.rl.networks as n; "
     "assert pickle.loads(pickle.dumps(Critic([0.0] * 12, [1.0] * 12))).__class__ is n.Critic", "torch"),
    ("from quadgen.sim.learning.env import GainTuningEnv, OBS_SPACE; import quadgen, gymnasium; "
     "assert quadgen.ENV_ID in gymnasium.registry"
     " and GainTuningEnv.__module__ == 'quadgen.sim.learning.env'", "gymnasium"),
])
def test_lazy_classes_import_their_library_on_first_use(code, loads):
    res = subprocess.run([sys.executable, "-c", f"{code}\nimport sys\nprint({loads!r} in sys.modules)"],
                         capture_output=True, text=True, timeout=120, env=_env())
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == "True"


def test_gymnasium_makes_the_env_without_importing_quadgen_first():
    """gymnasium 1.x has no plugin entry points: its "module:id" form imports quadgen, which registers
    the id because gymnasium is imported (quadgen/__init__.py)."""
    code = ("import sys, gymnasium\nassert 'quadgen' not in sys.modules\n"
            "env = gymnasium.make('quadgen:quadgen/GainTuning-v0')\n"
            "obs, _ = env.reset(seed=0)\nprint(type(env.unwrapped).__name__, obs.shape)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=_env())
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == "GainTuningEnv (12,)"
