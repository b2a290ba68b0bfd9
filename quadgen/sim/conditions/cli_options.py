"""The options several commands take that name the simulator's registries, declared once: ``--scenario``
and ``--trajectory`` (one help text each, the names listed in it from
:func:`quadgen.sim.conditions.scenarios.scenario_names` and
:func:`quadgen.sim.reference.trajectories.trajectory_names`).

``--params`` and ``--plant-params`` are declared in :mod:`quadgen.io.cli_options` (they need no
registry, so ``quadgen codegen`` takes them without importing the simulator) and re-exported here, so
that a command takes all its shared options from one module.  A ``note`` adds what an option means for
one command (``quadgen train``: "with --resume: the run's") after the default.
``tests/test_cli_options.py`` checks that every command declares them through here.
"""

from __future__ import annotations

import argparse

from quadgen.io.cli_options import PARAMS_HELP, PLANT_PARAMS_HELP, add_params_option, add_plant_params_option
from quadgen.sim.conditions.scenarios import scenario_names
from quadgen.sim.reference.trajectories import trajectory_names

__all__ = ["PARAMS_HELP", "PLANT_PARAMS_HELP", "SCENARIO_HELP", "TRAJECTORY_HELP", "add_params_option",
           "add_plant_params_option", "add_scenario_option", "add_trajectory_option"]

SCENARIO_HELP = f"disturbance scenario: {', '.join(scenario_names())} or a scenario TOML file"
TRAJECTORY_HELP = (f"a built-in trajectory ({', '.join(trajectory_names())}) or a CSV file with columns t,x,y,z,yaw "
                   "(NED, m, rad)")
#: What ``--scenario`` and ``--trajectory`` fly when not given.
DEFAULT_SCENARIO, DEFAULT_TRAJECTORY = "nominal", "paper"


def _default(value: str, note: str) -> str:
    return f"(default {value}; {note})" if note else f"(default {value})"


def add_scenario_option(parser: argparse.ArgumentParser, default: str | None = DEFAULT_SCENARIO,
                        note: str = "") -> argparse.Action:
    """``--scenario NAME|FILE`` (default nominal; ``default=None`` for a command that must tell whether it
    was given, e.g. to take a resumed run's, and flies nominal otherwise)."""
    return parser.add_argument("--scenario", default=default,
                               help=f"{SCENARIO_HELP} {_default(DEFAULT_SCENARIO, note)}")


def add_trajectory_option(parser: argparse.ArgumentParser, note: str = "") -> argparse.Action:
    """``--trajectory NAME|FILE.csv`` (default paper)."""
    return parser.add_argument("--trajectory", default=DEFAULT_TRAJECTORY,
                               help=f"{TRAJECTORY_HELP} {_default(DEFAULT_TRAJECTORY, note)}")
