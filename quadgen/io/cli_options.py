"""The file options several commands take, declared once: ``--params`` and ``--plant-params`` (one help
text, one type and one metavar each; docs/cli.md).

A command adds them with ``add_params_option(parser)`` and ``add_plant_params_option(parser)``; where an
option means a little more for one command (``quadgen train --resume`` reads the run's, ``quadgen log``
takes the eq-26 rate from the parameters), the command passes a ``note``, which the help adds in
parentheses.  They need nothing but argparse, so every command may take them (``quadgen codegen``
imports nothing of the simulator); the options that list names of the simulator's registries
(``--scenario``, ``--trajectory``) are in :mod:`quadgen.sim.conditions.cli_options`.  ``tests/test_cli_options.py``
checks that every command declares them through here.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["PARAMS_HELP", "PLANT_PARAMS_HELP", "add_params_option", "add_plant_params_option", "with_note"]

PARAMS_HELP = "parameter TOML overriding the defaults"
PLANT_PARAMS_HELP = ("plant-parameter TOML: the simulated vehicle differs from the controller's model ([vehicle] mass, "
                     "inertia, arm, Tmax, motor_tau_s over --params; [plant] drag_xy, drag_z, motor_tau_s); "
                     "docs/robustness.md")


def with_note(text: str, note: str) -> str:
    """``text``, with `` (note)`` after it where there is one."""
    return f"{text} ({note})" if note else text


def add_params_option(parser: argparse.ArgumentParser, note: str = "") -> argparse.Action:
    """``--params FILE``: the parameter TOML (a Path, default None: the paper's parameters)."""
    return parser.add_argument("--params", type=Path, default=None, metavar="FILE", help=with_note(PARAMS_HELP, note))


def add_plant_params_option(parser: argparse.ArgumentParser, note: str = "") -> argparse.Action:
    """``--plant-params FILE``: the simulated vehicle where it differs from the model (a Path, default None)."""
    return parser.add_argument("--plant-params", type=Path, default=None, metavar="FILE",
                               help=with_note(PLANT_PARAMS_HELP, note))
