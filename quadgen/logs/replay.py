"""`quadgen replay`: fly a log's reference through quadgen's simulator and compare the two flights.

The reference is the one :mod:`quadgen.logs.reference` extracts (the flight segment, agent rate,
origin at the start).  The simulated vehicle starts at rest at its first point and flies it with
quadgen's controller (fixed gains or an agent checkpoint) under a scenario (``nominal`` by default).
Both flights are scored on the same agent steps: those inside the log's airborne segments, and for
the position error those where the logged reference sets all three axes.  The log's ||e_eta|| is
against PX4's attitude setpoint, the simulation's against quadgen's own reference: the same
metric of two controllers on one path.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.logs import metrics
from quadgen.logs.errors import LogError
from quadgen.logs.figures import plot_position_overlay
from quadgen.logs.reader import FlightLogFile
from quadgen.logs.reference import FlownReference, extract_reference
from quadgen.logs.segments import Window, airborne_segments, clip_segments, mask_of
from quadgen.model.params import Params
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring import figures
from quadgen.sim.scoring.metrics import FlightMetrics

__all__ = ["replay", "write_replay_outputs"]


def _scores(err: np.ndarray, pos_err: np.ndarray) -> dict[str, Any]:
    ok = np.isfinite(err)
    out: dict[str, Any] = FlightMetrics.from_errors(err[ok]).to_dict() if np.any(ok) else {"rmse": None}
    pe = pos_err[np.isfinite(pos_err)]
    out["position_rmse_m"] = float(np.sqrt(np.mean(pe**2))) if pe.size else None
    out["position_max_m"] = float(pe.max()) if pe.size else None
    return out


def replay(log: FlightLogFile, window: Window, params: Params, scenario: str = "nominal",
           gains: np.ndarray | None = None, policy: Callable[[np.ndarray], np.ndarray] | None = None,
           backend: str = "c", seed: int = 0) -> tuple[dict[str, Any], dict[str, Any]]:
    """(report, arrays for the figures): the log and its simulation scored on the same steps."""
    bounds = window.bounds(log)
    ref: FlownReference = extract_reference(log, bounds, params.agent.period_s)
    flight = make_flight(params, scenario, ref.trajectory(), 1, backend)
    sim = fly(flight, [seed], policy=policy, gains=gains)
    t_rel = sim.t
    t_log = ref.segment.start + t_rel
    airborne = mask_of(clip_segments(airborne_segments(log), bounds), t_log)
    e_log, _, _ = metrics.attitude_errors(log, t_log)
    err_log = np.where(airborne, np.linalg.norm(e_log, axis=1), np.nan)
    err_sim = np.where(airborne, sim.err_norm[:, 0], np.nan)
    p_log, r_log, _, source = metrics.position_errors(log, t_log)
    full = airborne & np.all(np.isfinite(r_log), axis=1)
    p_log_rel = p_log - ref.origin
    p_sim = sim.x[:, 0, 0:3]
    r_sim = sim.ref[:, 0, 0:3]
    pos_log = np.where(full, np.linalg.norm(r_log - p_log, axis=1), np.nan)
    pos_sim = np.where(full, np.linalg.norm(r_sim - p_sim, axis=1), np.nan)
    if not np.any(np.isfinite(err_log)):
        raise LogError(f"{log.path}: no airborne agent step of the flight segment has an attitude estimate "
                       "and reference to compare with")
    report = {
        "log_file": str(log.path), "segment": ref.segment.to_dict(), "reference": ref.summary(),
        "scenario": scenario, "steps": int(np.count_nonzero(airborne)),
        "log": _scores(err_log, pos_log), "simulation": _scores(err_sim, pos_sim),
        "warnings": list(log.warnings), "position_reference": source,
    }
    arrays = {"t": t_rel, "err_log": err_log, "err_sim": err_sim, "ref": r_sim,
              "p_log": p_log_rel, "p_sim": p_sim}
    return report, arrays


def write_replay_outputs(out: Path, report: dict[str, Any], arrays: dict[str, Any]) -> list[Path]:
    """The overlay figures (error norm, position), each written atomically."""
    out.mkdir(parents=True, exist_ok=True)
    t = arrays["t"]
    ok = np.isfinite(arrays["err_log"]) & np.isfinite(arrays["err_sim"])
    paths = [figures.plot_error_norm(t[ok], {"log": arrays["err_log"][ok], "simulation": arrays["err_sim"][ok]},
                                     out / "replay_error_norm.png", corners=None,
                                     title="Attitude error norm: log and quadgen simulation of its reference")]
    paths.append(plot_position_overlay(t, arrays["ref"], arrays["p_log"], arrays["p_sim"], out / "replay_position.png"))
    return paths
