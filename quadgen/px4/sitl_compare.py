"""The same controller on the other plant: ``quadgen sitl`` (the compiled flight C against quadgen's
Python plant) on the trajectory and vehicle that SIH flies.

Vehicle: the quadgen parameters SIH was set to (:mod:`quadgen.px4.vehicle`); motor lag: quadgen's first-order
lag with SIH_T_TAU; no drag (SIH_KDV = SIH_KDW = 0), no noise.  Trajectory: the whole task (take-off
ramp, hover, circle, hover, landing ramp); the circle figure is the RMSE of ||e_eta|| over the same
window PX4 flies in Offboard (:class:`quadgen.px4.reference.OffboardWindow`), sampled at the agent steps.
Actor: the one baked into generated/c (what the PX4 module flies), named in its header.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.codegen.actor_weights import PAPER_OBSERVATION
from quadgen.codegen.paths import ROOT, generated_dir
from quadgen.deploy import actor_export as ax
from quadgen.deploy.export import checkpoint_actor
from quadgen.deploy.sitl import run_sitl
from quadgen.model.params import Params
from quadgen.px4.reference import OffboardWindow
from quadgen.sim.conditions.scenarios import ScenarioConfig


def baked_actor_source() -> Path | None:
    """The checkpoint generated/c/quadgen_actor.c (of :func:`~quadgen.codegen.paths.generated_dir`, the C the
    PX4 module builds) was exported from (its header names it relative to the checkout or site-packages),
    if it is there."""
    try:
        head = (generated_dir() / "c" / "quadgen_actor.c").read_text().splitlines()[0]
    except (OSError, IndexError):
        return None
    m = re.search(r"\(source: ([^)]+)\)", head)
    if not m:
        return None
    path = ROOT / m.group(1)
    return path if path.is_file() else None


def sitl_run(params: Params, gains: str, motor_lag_s: float, window: OffboardWindow,
             feedforward: bool = False) -> dict[str, Any]:
    """Fly ``quadgen sitl`` once; RMSE of ||e_eta|| (rad) over the window's parts and the whole flight.

    ``feedforward``: the reference carries the trajectory's velocity and acceleration, as the SIH
    circle's setpoints do (``--feedforward full``): the same setpoints for the same controller."""
    kind = PAPER_OBSERVATION
    if gains == "agent":  # the observation kind it was trained on: the autopilot is rendered for it
        actor = checkpoint_actor(baked_actor_source())
        arrays, source, kind = actor.arrays, actor.source, actor.observation
    elif gains == "manual":
        arrays, source = ax.random_actor_arrays(0), "manual gains (actor off)"
    else:
        raise ValueError(f"quadgen sitl flies quadgen's controller: gains 'manual' or 'agent', not {gains!r}")
    scen = ScenarioConfig(name=f"motor_lag_{motor_lag_s:g}s", motor_tau_s=float(motor_lag_s))
    res = run_sitl(arrays, params, scenario=scen, trajectory=window.traj, actor_enabled=gains == "agent",
                   feedforward=feedforward, observation=kind)

    def part(a: float, b: float) -> np.ndarray:
        return res.err_norm[(res.t >= window.t_start + a) & (res.t <= window.t_start + b)]
    circle = part(0.0, window.duration)
    return {
        "gains": gains, "actor": source, "observation": kind, "motor_lag_s": motor_lag_s,
        "feedforward": bool(feedforward),
        "att_err_rmse_rad": float(np.sqrt(np.mean(circle ** 2))),
        "att_err_rmse_parts_rad": {k: float(np.sqrt(np.mean(part(a, b) ** 2))) for k, (a, b) in window.parts().items()},
        "att_err_max_rad": float(circle.max()),
        "att_err_rmse_full_rad": res.rmse,
        "samples": int(circle.size),
        "status_counts": res.status_counts,
    }
