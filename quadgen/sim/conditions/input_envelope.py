"""A flight's inputs against the plausible envelope, where they enter a command (docs/plausibility.md).

:func:`check_flight_inputs` is what ``simulate``, ``evaluate``, ``linearize``, ``sitl``, ``train``,
``optimize-gains``, ``robustness`` and ``replay`` call once every input is read: the parameter file (the
controller's model), the scenario, the plant file and a gains file, each against
:mod:`quadgen.model.plausibility`; :func:`check_scenario` and :func:`check_gains` are its parts for a
command that reads several scenarios or gains files (``robustness``).  The first value outside is
refused in one line naming its file (a ParamsError or ScenarioError: exit 2) unless the command was
given ``--force`` (:func:`add_force_option`), which flies it and says so on stderr, one note per value.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from quadgen.model import plausibility
from quadgen.model.params import Params, ParamsError
from quadgen.sim.conditions.scenario_config import ScenarioError

__all__ = ["ENVELOPE_FORCE_HELP", "add_force_option", "check_flight_inputs", "check_gains", "check_scenario"]

#: What ``--force`` lifts, as the commands' help says it.
ENVELOPE_FORCE_HELP = ("fly inputs beyond the plausible envelope (docs/plausibility.md: wind, motor lag, mass and "
                       "inertia ratios, rates, gains outside the optimiser's box), with a note for each")


def add_force_option(parser: argparse.ArgumentParser, flag: str = "--force", also: str = "") -> None:
    """The option that lifts the envelope (``flag``; ``also``: what else the same option does, first)."""
    parser.add_argument(flag, action="store_true", help=f"{also}; also: {ENVELOPE_FORCE_HELP}" if also
                        else ENVELOPE_FORCE_HELP)


def _note(line: str) -> None:
    print(line, file=sys.stderr)


def check_flight_inputs(params: Params, scenario: Any, scenario_name: str, plant: Any = None,
                        gains: np.ndarray | None = None, gains_source: str = "", force: bool = False) -> None:
    """Refuse (or with ``force`` note) the inputs beyond the envelope: ``params`` (``--params``), the
    ``scenario`` (a ScenarioConfig, as read: before a plant file adds its drag and lag), ``plant`` (a
    :class:`quadgen.sim.conditions.plant_params.PlantSpec` or None), ``gains`` (a gain vector read from the file
    ``gains_source``, None for the manual gains)."""
    plausibility.refuse(plausibility.params_violations(params), str(params.source), ParamsError, force, _note)
    check_scenario(params, scenario, scenario_name, force)
    if plant is not None:
        plausibility.refuse(plausibility.plant_violations(plant.params, params, plant.motor_tau_s), str(plant.source),
                            ParamsError, force, _note)
    if gains is not None:
        check_gains(params, gains, gains_source, force)


def check_scenario(params: Params, scenario: Any, scenario_name: str, force: bool = False) -> None:
    """Refuse (or note) the ``scenario`` (a ScenarioConfig, as read) beyond the envelope of ``params``' vehicle."""
    plausibility.refuse(plausibility.scenario_violations(scenario, params), f"scenario {scenario_name}",
                        ScenarioError, force, _note)


def check_gains(params: Params, gains: np.ndarray, gains_source: str, force: bool = False) -> None:
    """Refuse (or note) a gain vector read from the file ``gains_source`` beyond the envelope of ``params``."""
    plausibility.refuse(plausibility.gains_violations(gains, params), gains_source, ParamsError, force, _note)
