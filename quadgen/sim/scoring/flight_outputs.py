"""What `quadgen simulate --out DIR` writes for one single-vehicle flight: ``timeseries.csv`` at the
agent rate (unit-suffixed columns: state, reference, ||e_eta||, attitude references, thrust commands,
gains), with ``--controller-log`` ``timeseries_controller.csv`` at the controller rate, and the
error-norm, position and 3-D figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadgen.model import layout
from quadgen.sim.engine.controller_log import ControllerLog, unit_suffix
from quadgen.sim.engine.runner import FlightLog
from quadgen.sim.scoring import figures
from quadgen.sim.scoring.metrics import write_timeseries_csv

__all__ = ["OUTPUT_NAMES", "agent_rate_columns", "write_flight_outputs"]

#: Every file :func:`write_flight_outputs` may write: the agent-rate CSV, the controller-rate CSV, the figures.
TIMESERIES, CONTROLLER_CSV = "timeseries.csv", "timeseries_controller.csv"
FIGURES: tuple[str, ...] = ("error_norm.png", "position.png", "path3d.png")
OUTPUT_NAMES: tuple[str, ...] = (TIMESERIES, CONTROLLER_CSV, *FIGURES)


def agent_rate_columns(log: FlightLog, ctrl: ControllerLog | None, k_per_agent: int) -> dict[str, np.ndarray]:
    """The columns of timeseries.csv: one row per agent step, t = 0, Ts, ..., with the controller's
    attitude references, thrust commands and gains at that time (from the controller log)."""
    x, ref = log.x[:, 0], log.ref[:, 0]
    cols: dict[str, np.ndarray] = {"t_s": np.round(log.t, 9)}
    cols.update({unit_suffix(name): x[:, i] for i, name in enumerate(layout.STATE)})
    cols.update({unit_suffix(name): ref[:, i] for i, name in enumerate(layout.REF[: ref.shape[1]])})
    cols["err_norm_rad"] = log.err_norm[:, 0]
    if ctrl is not None and len(ctrl):
        full = ctrl.columns()
        rows = np.minimum(np.arange(log.t.size) * k_per_agent, len(ctrl) - 1)
        names = ["phi_r_rad", "theta_r_rad", *(f"T_cmd{i}_N" for i in range(1, 5)),
                 *(unit_suffix(n) for n in layout.TUNED_GAINS), "saturated"]
        cols.update({n: full[n][rows] for n in names})
    else:
        gains = np.vstack([log.gains[:, 0], log.gains[-1:, 0]])  # gains in effect from each t on
        cols.update({unit_suffix(name): gains[:, i] for i, name in enumerate(layout.TUNED_GAINS)})
    return cols


def write_flight_outputs(out: Path, log: FlightLog, label: str = "manual", title: str = "",
                         ctrl: ControllerLog | None = None, k_per_agent: int = 20,
                         controller_csv: bool = False, corners=None) -> list[Path]:
    """The time series CSV(s) and the figures of one single-vehicle flight, each written atomically."""
    out.mkdir(parents=True, exist_ok=True)
    x, ref = log.x[:, 0], log.ref[:, 0]
    paths = [out / TIMESERIES, *(out / name for name in FIGURES)]
    write_timeseries_csv(paths[0], agent_rate_columns(log, ctrl, k_per_agent))
    if controller_csv and ctrl is not None:
        paths.append(write_timeseries_csv(out / CONTROLLER_CSV, ctrl.columns()))
    sub = f"\n{title}" if title else ""
    figures.plot_error_norm(log.t[1:], {label: log.agent_err[:, 0]}, paths[1], corners=corners,
                            title=f"Attitude error norm{sub}")
    figures.plot_position_tracking(log.t, x[:, 0:3], ref[:, 0:3], paths[2], title=f"Position tracking{sub}")
    figures.plot_path_3d(x[:, 0:3], ref[:, 0:3], paths[3], title=f"Flight path{sub}")
    return paths
