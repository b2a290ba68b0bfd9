"""The options several commands take (``--params``, ``--scenario``, ``--plant-params``, ``--trajectory``)
are declared once: one help text, one type and one metavar each (quadgen/io/cli_options.py for the two
file options, which ``quadgen codegen`` takes without importing the simulator; quadgen/sim/conditions/cli_options.py
for the two that list the simulator's registries, and the re-exported file options).

Every command's parser is caught as it parses (``ArgumentParser.parse_args`` replaced by one that hands
the parser back), and its actions are compared with the shared declaration; a walk of the package's
source finds no ``add_argument`` of these options outside the shared modules.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import pytest

from quadgen import cli
from quadgen.sim.conditions import cli_options

PACKAGE = Path(__file__).resolve().parents[1] / "quadgen"
#: Commands that declare the options themselves, in modules that are other engineers' at present
#: (quadgen/px4, quadgen/deploy/sitl*.py): to move onto the shared helpers.  The table can only shrink.
KNOWN_OWN_DECLARATIONS: frozenset[tuple[str, str]] = frozenset()
#: The command-line module of the commands above, by the command's name.
KNOWN_MODULES = {"px4": "quadgen/px4/px4_cli.py", "sitl": "quadgen/deploy/sitl_cli.py"}


class _Parsed(BaseException):
    """Raised with the parser instead of parsing (a BaseException: no command's ``except`` catches it)."""


@pytest.fixture(scope="module")
def parsers() -> dict[str, argparse.ArgumentParser]:
    """Every command's parser, and each sub-command's, by its ``prog``."""
    found: dict[str, argparse.ArgumentParser] = {}
    original = argparse.ArgumentParser.parse_args

    def catch(self, args=None, namespace=None):
        raise _Parsed(self)

    argparse.ArgumentParser.parse_args = catch  # type: ignore[method-assign]
    try:
        for name, (entry, _) in cli.COMMANDS.items():
            try:
                entry([])
            except _Parsed as caught:
                found[name] = caught.args[0]
    finally:
        argparse.ArgumentParser.parse_args = original  # type: ignore[method-assign]
    for parser in list(found.values()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                found.update(action.choices)
    return found


def _option(parser: argparse.ArgumentParser, flag: str) -> argparse.Action | None:
    return next((a for a in parser._actions if flag in a.option_strings), None)


SHARED = [("--params", cli_options.PARAMS_HELP, Path, "FILE"),
          ("--plant-params", cli_options.PLANT_PARAMS_HELP, Path, "FILE"),
          ("--scenario", cli_options.SCENARIO_HELP, None, None),
          ("--trajectory", cli_options.TRAJECTORY_HELP, None, None)]


@pytest.mark.parametrize(("flag", "text", "kind", "metavar"), SHARED)
def test_every_command_declares_the_option_once(parsers, flag, text, kind, metavar):
    users = {prog: a for prog, p in parsers.items() if (a := _option(p, flag)) is not None}
    assert users, flag
    for prog, action in users.items():
        if (KNOWN_MODULES.get(prog), flag) in KNOWN_OWN_DECLARATIONS:
            continue
        assert action.help.startswith(text), (prog, action.help)
        assert action.type is kind and action.metavar == metavar, (prog, action.type, action.metavar)


def test_the_commands_that_take_them(parsers):
    """Which commands take the shared options (a command that loses one is a change of its interface)."""
    takes = {flag: sorted(prog for prog, p in parsers.items() if _option(p, flag) is not None)
             for flag, *_ in SHARED}
    assert takes["--scenario"] == sorted(["run", "simulate", "train", "evaluate", "export", "sitl",
                                          "optimize-gains", "replay"])
    assert takes["--plant-params"] == sorted(["simulate", "train", "evaluate", "sitl", "optimize-gains"])
    assert takes["--trajectory"] == sorted(["simulate", "evaluate", "sitl"])
    assert set(takes["--params"]) >= {"selfcheck", "codegen", "simulate", "train", "evaluate", "export", "sitl",
                                      "optimize-gains", "linearize", "certify", "log", "replay", "identify",
                                      "robustness", "fit"}


def _own_declarations() -> set[tuple[str, str]]:
    flags = {flag for flag, *_ in SHARED}
    homes = (PACKAGE / "io" / "cli_options.py", PACKAGE / "sim" / "conditions" / "cli_options.py")
    found = set()
    for path in sorted(PACKAGE.rglob("*.py")):
        if path in homes:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "add_argument" and node.args
                    and isinstance(node.args[0], ast.Constant) and node.args[0].value in flags):
                found.add((path.relative_to(PACKAGE.parent).as_posix(), node.args[0].value))
    return found


def test_no_command_declares_them_itself():
    found = _own_declarations() - KNOWN_OWN_DECLARATIONS
    assert not found, "declared by hand (use quadgen.io.cli_options or quadgen.sim.conditions.cli_options): " + \
        ", ".join(map(str, sorted(found)))


def test_known_own_declarations_only_shrink():
    stale = KNOWN_OWN_DECLARATIONS - _own_declarations()
    assert not stale, f"KNOWN_OWN_DECLARATIONS lists what no longer occurs; remove: {sorted(stale)}"


def test_the_helpers_parse_as_before(tmp_path):
    p = argparse.ArgumentParser()
    cli_options.add_params_option(p)
    cli_options.add_plant_params_option(p)
    cli_options.add_scenario_option(p)
    cli_options.add_trajectory_option(p)
    args = p.parse_args([])
    assert (args.params, args.plant_params, args.scenario, args.trajectory) == (None, None, "nominal", "paper")
    args = p.parse_args(["--params", "a.toml", "--plant-params", "b.toml", "--scenario", "wind3",
                         "--trajectory", "figure8"])
    assert (args.params, args.plant_params, args.scenario, args.trajectory) == (
        Path("a.toml"), Path("b.toml"), "wind3", "figure8")
    q = argparse.ArgumentParser()
    cli_options.add_scenario_option(q, default=None, note="with --resume: the run's")
    cli_options.add_params_option(q, note="with --resume: default OUT/params.toml")
    assert q.parse_args([]).scenario is None
    assert _option(q, "--scenario").help.endswith("(default nominal; with --resume: the run's)")
    assert _option(q, "--params").help == "parameter TOML overriding the defaults (with --resume: default " \
        "OUT/params.toml)"
