"""`quadgen log`: every analysis of one flight log, each either computed or refused with its reason.

:func:`analyse_log` returns a strict-JSON-ready dict: the log's description, the window, the armed
and airborne segments, then ``attitude`` (||e_eta|| and eq 26), ``position``, ``motors`` and
``reference`` (the flown path as a trajectory CSV).  A part the log cannot support is
``{"available": false, "reason": "..."}`` (e.g. an older topic set without actuator_motors); when
no part is available the whole analysis is a LogError naming every reason.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.logs import metrics
from quadgen.logs.errors import LogError
from quadgen.logs.reader import FlightLogFile
from quadgen.logs.reference import FlownReference, extract_reference
from quadgen.logs.segments import Window, airborne_segments, armed_segments, clip_segments, total_s
from quadgen.model.params import Params
from quadgen.sim.scoring import figures

__all__ = ["UNITS", "analyse_log", "write_log_outputs"]

#: Units of the report's keys (a key means the same wherever it appears).
UNITS: dict[str, str] = {
    "duration_s": "s", "start_s": "s", "end_s": "s", "armed_s": "s", "airborne_s": "s", "t_max_s": "s",
    "agent_period_s": "s", "rmse": "rad", "max_err": "rad", "mean_err": "rad", "rmse_axes": "rad (phi, theta, psi)",
    "bin_counts": "agent steps per eq (26) bin, worst first", "reward_sum": "1 (eq 26, summed over the steps)",
    "reward_per_step": "1 (eq 26, mean)", "n_steps": "agent steps", "rmse_m": "m", "max_m": "m",
    "rmse_horizontal_m": "m", "rmse_vertical_m": "m", "origin_m": "m (NED, log frame)",
    "share_any": "1 (fraction of samples)", "share_upper": "1", "share_lower": "1", "share_upper_per_motor": "1",
    "share_lower_per_motor": "1", "mean_command": "1 (0 = lowest, 1 = full thrust)", "rate_hz": "Hz",
    "share_filled_from_estimate": "1",
}


def _part(log: FlightLogFile, fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """``fn()`` marked available, or its LogError (without the file name) as the reason."""
    try:
        return {"available": True, **fn()}
    except LogError as exc:
        return {"available": False, "reason": str(exc).removeprefix(f"{log.path}: ")}


def analyse_log(log: FlightLogFile, window: Window, params: Params) -> tuple[dict[str, Any], dict[str, Any]]:
    """(report, arrays for the figures and the CSV) of ``log`` inside ``window``."""
    bounds = window.bounds(log)
    armed = clip_segments(armed_segments(log), bounds)
    airborne = clip_segments(airborne_segments(log), bounds)
    report: dict[str, Any] = {
        "log": log.info(),
        "window": bounds.to_dict(),
        "warnings": list(log.warnings),
        "integrity": log.integrity.to_dict(),
        "segments": {"armed": [s.to_dict() for s in armed], "airborne": [s.to_dict() for s in airborne],
                     "armed_s": total_s(armed), "airborne_s": total_s(airborne)},
    }
    arrays: dict[str, Any] = {}
    if not airborne:
        raise LogError(f"{log.path}: no airborne segment (armed and not landed) between {bounds.start:.1f} s and "
                       f"{bounds.end:.1f} s; armed for {total_s(armed):.1f} s")
    grid = metrics.agent_grid(airborne, params.agent.period_s)
    arrays["grid"] = grid
    report["attitude"] = _part(log, lambda: metrics.attitude_metrics(log, grid, params))
    report["position"] = _part(log, lambda: metrics.position_metrics(log, grid))
    report["motors"] = _part(log, lambda: metrics.motor_saturation(log, airborne))

    def reference() -> dict[str, Any]:
        ref = extract_reference(log, bounds, params.agent.period_s)
        arrays["reference"] = ref
        return ref.summary()

    report["reference"] = _part(log, reference)
    parts = ("attitude", "position", "motors", "reference")
    if not any(report[p]["available"] for p in parts):
        raise LogError(f"{log.path}: " + "; ".join(report[p]["reason"] for p in parts))
    report["units"] = UNITS
    return report, arrays


def _error_series(log: FlightLogFile, grid: metrics.AgentGrid) -> tuple[np.ndarray, np.ndarray]:
    e, _, _ = metrics.attitude_errors(log, grid.t)
    norm = np.linalg.norm(e, axis=1)
    ok = np.isfinite(norm)
    return grid.t[ok], norm[ok]


def write_log_outputs(out: Path, log: FlightLogFile, report: dict[str, Any], arrays: dict[str, Any]) -> list[Path]:
    """The figures (error norm, position) and reference.csv of the available parts, each atomically."""
    out.mkdir(parents=True, exist_ok=True)
    grid: metrics.AgentGrid = arrays["grid"]
    written: list[Path] = []
    if report["attitude"]["available"]:
        t, err = _error_series(log, grid)
        written.append(figures.plot_error_norm(
            t, {"log": err}, out / "error_norm.png", corners=None,
            title=f"Attitude error norm at the agent steps ({log.path.name}, time since the log's start)"))
    if report["position"]["available"]:
        p, r, _, source = metrics.position_errors(log, grid.t)
        written.append(figures.plot_position_tracking(grid.t, p, r, out / "position.png",
                                                      title=f"Position vs {source} ({log.path.name})"))
    ref: FlownReference | None = arrays.get("reference")
    if ref is not None:
        written.append(ref.write_csv(out / "reference.csv"))
    return written
