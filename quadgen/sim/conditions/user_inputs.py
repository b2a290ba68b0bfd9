"""The flight inputs every command takes (scenario, trajectory, parameters), checked once, the same way.

``flight_trajectory`` refuses a trajectory that is too short to fly (less than one agent step) or
longer than :data:`quadgen.sim.reference.trajectories.MAX_DURATION_S`, and notes a long one on stderr.
``is_paper_task`` says whether a flight is the paper's nominal task (so that the paper's figures
are printed beside it, and beside nothing else).
"""

from __future__ import annotations

import sys
from typing import Any

from quadgen.model.params import Params, load_params
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.reference.trajectories import check_duration, get_trajectory
from quadgen.sim.reference.trajectory_base import Trajectory

__all__ = ["LONG_FLIGHT_S", "flight_trajectory", "is_paper_task"]

#: A trajectory longer than this (s) is flown, with a note saying how much longer than the paper's task.
LONG_FLIGHT_S = 600.0
_PAPER_S = 45.0


def flight_trajectory(spec: str | Any, params: Params, quiet: bool = False) -> Trajectory:
    """The trajectory ``spec`` (a name, a CSV path or a Trajectory) for ``params``, checked for flight."""
    traj = get_trajectory(spec, params.trajectory) if isinstance(spec, str) else spec
    check_duration(traj, params.agent.period_s, str(spec) if isinstance(spec, str) else None)
    if traj.duration > LONG_FLIGHT_S and not quiet:
        steps = int(round(traj.duration / params.agent.period_s))
        print(f"note: the trajectory lasts {traj.duration:g} s ({steps} agent steps), "
              f"{traj.duration / _PAPER_S:.0f} times the paper's 45 s task; each flight takes that much longer",
              file=sys.stderr)
    return traj


def is_paper_task(scenario: Any, trajectory: Any, params: Params) -> bool:
    """True for the paper's nominal task: scenario ``nominal``, trajectory ``paper``, the shipped parameters."""
    scen = get_scenario(scenario) if isinstance(scenario, str) else scenario
    name = trajectory.strip().lower() if isinstance(trajectory, str) else None
    return bool(scen.is_nominal and getattr(scen, "name", "") == "nominal" and name == "paper"
                and params == load_params())
