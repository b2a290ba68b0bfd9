"""A flight's inputs against the plausible envelope, where they enter a command (docs/plausibility.md).

:func:`check_flight_inputs` is what ``simulate`` and ``evaluate`` call once every input is read: the
parameter file (the controller's model), the scenario, the plant file and a gains file, each against
:mod:`quadgen.model.plausibility`.  The first value outside is refused in one line naming its file (a
ParamsError or ScenarioError: exit 2) unless the command was given ``--force``, which flies it and
says so on stderr, one note per value.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from quadgen.model import plausibility
from quadgen.model.params import Params, ParamsError
from quadgen.sim.scenario_config import ScenarioError

__all__ = ["check_flight_inputs"]


def _note(line: str) -> None:
    print(line, file=sys.stderr)


def check_flight_inputs(params: Params, scenario: Any, scenario_name: str, plant: Any = None,
                        gains: np.ndarray | None = None, gains_source: str = "", force: bool = False) -> None:
    """Refuse (or with ``force`` note) the inputs beyond the envelope: ``params`` (``--params``), the
    ``scenario`` (a ScenarioConfig, as read: before a plant file adds its drag and lag), ``plant`` (a
    :class:`quadgen.sim.plant_params.PlantSpec` or None), ``gains`` (a gain vector read from the file
    ``gains_source``, None for the manual gains)."""
    plausibility.refuse(plausibility.params_violations(params), str(params.source), ParamsError, force, _note)
    plausibility.refuse(plausibility.scenario_violations(scenario, params), f"scenario {scenario_name}",
                        ScenarioError, force, _note)
    if plant is not None:
        plausibility.refuse(plausibility.plant_violations(plant.params, params, plant.motor_tau_s), str(plant.source),
                            ParamsError, force, _note)
    if gains is not None:
        plausibility.refuse(plausibility.gains_violations(gains, params), gains_source, ParamsError, force, _note)
