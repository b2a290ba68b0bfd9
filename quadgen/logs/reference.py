"""The flown reference of a log as a quadgen trajectory (CSV ``t, x, y, z, yaw``).

What PX4's position controller tracked (trajectory_setpoint, else vehicle_local_position_setpoint),
sampled and held at the agent steps over one armed segment (the one with the most airborne time
inside the window).  Where the reference leaves an axis uncontrolled (NaN: a velocity-controlled
take-off or landing, a yaw left free) the estimated position (or heading) stands in: the path the
vehicle actually flew there.  The origin is the estimated position at the segment's start, so a flight
that starts on the ground starts at (0, 0, 0) with z = 0 the ground, as quadgen's simulator expects
(NED, z down: an altitude of 2 m is z = -2); z is kept at or above the ground (z <= 0).  The file is the format
:class:`quadgen.sim.reference.trajectories.CsvTrajectory` reads (``quadgen simulate --trajectory FILE.csv``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.logs import signals
from quadgen.logs.errors import LogError
from quadgen.logs.metrics import MAX_GAP_S, position_errors
from quadgen.logs.reader import FlightLogFile
from quadgen.logs.resample import interp_quaternions
from quadgen.logs.segments import Segment, airborne_segments, armed_segments, clip_segments, total_s
from quadgen.sim.engine.attitude import quat_to_euler_zyx
from quadgen.sim.reference.trajectories import CSV_COLUMNS, CsvTrajectory
from quadgen.sim.scoring.metrics import write_timeseries_csv

__all__ = ["FlownReference", "extract_reference", "flight_segment"]


@dataclass(frozen=True)
class FlownReference:
    """The reference on an agent-rate grid from 0 (the segment's start), in the segment's origin."""

    t: np.ndarray             # (n,) s from the segment's start
    values: np.ndarray        # (n, 4) x, y, z (m, NED, from the origin), yaw (rad)
    origin: np.ndarray        # (3,) the estimated position at the segment's start (log frame, m)
    segment: Segment          # in s since the log's start
    filled_share: float       # share of samples where an axis came from the estimate
    source: str

    def trajectory(self) -> CsvTrajectory:
        """As a quadgen trajectory (the same object ``--trajectory FILE.csv`` gives)."""
        return CsvTrajectory(self.t, self.values, source=f"{self.source} of the log")

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV columns t, x, y, z, yaw."""
        return dict(zip(CSV_COLUMNS, [self.t, *self.values.T], strict=True))

    def write_csv(self, path: str | Path) -> Path:
        """Write the CSV atomically (17 significant digits)."""
        return write_timeseries_csv(path, self.columns())

    def summary(self) -> dict[str, Any]:
        """For reports."""
        return {"segment": self.segment.to_dict(), "origin_m": self.origin.tolist(), "samples": int(self.t.size),
                "share_filled_from_estimate": self.filled_share, "source": self.source}


def flight_segment(log: FlightLogFile, window: Segment) -> Segment:
    """The armed segment (clipped to ``window``) with the most airborne time; LogError if none flies."""
    airborne = clip_segments(airborne_segments(log), window)
    best, best_air = None, 0.0
    for seg in clip_segments(armed_segments(log), window):
        air = total_s(clip_segments(airborne, seg))
        if air > best_air:
            best, best_air = seg, air
    if best is None:
        raise LogError(f"{log.path}: no airborne flight between {window.start:.1f} s and {window.end:.1f} s "
                       "(armed and not landed)")
    return best


def _fill(values: np.ndarray) -> np.ndarray:
    """NaN entries of each column interpolated from the valid ones (held at the ends)."""
    out = values.copy()
    idx = np.arange(values.shape[0])
    for j in range(values.shape[1]):
        ok = np.isfinite(values[:, j])
        if not np.any(ok):
            raise LogError(f"column {j} of the reference has no valid sample")
        out[~ok, j] = np.interp(idx[~ok], idx[ok], values[ok, j])
    return out


def extract_reference(log: FlightLogFile, window: Segment, period_s: float) -> FlownReference:
    """The reference of the flight segment inside ``window`` every ``period_s`` seconds."""
    seg = flight_segment(log, window)
    n = int(np.floor(seg.duration / period_s + 1e-9)) + 1
    if n < 2:
        raise LogError(f"{log.path}: the flight segment ({seg.duration:.2f} s) is shorter than one agent step")
    t_log = seg.start + np.arange(n) * period_s
    p, r, psi_r, source = position_errors(log, t_log)
    att = signals.attitude(log)
    psi = quat_to_euler_zyx(interp_quaternions(att.t, att.values, t_log, MAX_GAP_S))[:, 2]
    if not np.any(np.isfinite(psi)):
        psi = np.zeros(n)
    est = _fill(np.column_stack([p, psi]))  # CsvTrajectory unwraps the yaw column on reading
    ref = np.column_stack([r, psi_r])
    missing = ~np.isfinite(ref)
    ref = np.where(missing, est, ref)
    origin = est[0, 0:3].copy()
    ref[:, 0:3] -= origin
    ref[:, 2] = np.minimum(ref[:, 2], 0.0)  # estimate noise on the ground must not put the path below it
    return FlownReference(t=np.arange(n) * period_s, values=ref, origin=origin, segment=seg,
                          filled_share=float(np.mean(np.any(missing, axis=1))), source=source)
