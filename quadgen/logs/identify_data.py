"""The signals `quadgen identify` fits, on one uniform grid at the motor-command rate.

From the flight segment (the armed segment with the most airborne time in the window):

- ``u``: motor commands ``actuator_motors.control[0..3]`` (0..1), held between samples;
- ``omega``: body rates, the raw gyro of ``sensor_combined.gyro_rad`` (not the filtered
  ``vehicle_angular_velocity``: its low-pass adds a delay of its own);
- ``f``: specific force, ``sensor_combined.accelerometer_m_s2`` at its own sample time, less the
  estimator's accelerometer bias (``estimator_sensor_bias``) where that is logged and valid;
- ``q``/``eta``: attitude (``vehicle_attitude``); ``v``: NED velocity (``vehicle_local_position``);
- ``valid``: off the ground (land detector, with a margin, see :func:`segments.flying_mask`), every
  signal present; ``windows``: consecutive valid samples cut into pieces of ``window_s``.

The commands must be logged at ``MIN_RATE_HZ`` or more (the motor time constant is tens of
milliseconds): PX4's default logging profile writes actuator_motors at 10 Hz; ``SDLOG_PROFILE`` with
its high-rate bit (16) or system-identification bit (8) writes it at the control rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadgen.logs import signals
from quadgen.logs.errors import LogError
from quadgen.logs.reader import FlightLogFile
from quadgen.logs.reference import flight_segment
from quadgen.logs.resample import hold, interp_linear, interp_quaternions, uniform_grid
from quadgen.logs.segments import Segment, flying_mask
from quadgen.sim.engine.attitude import quat_to_euler_zyx

__all__ = ["IDENTIFY_NEEDS", "MIN_RATE_HZ", "IdentData", "check_vehicle", "prepare"]

MIN_RATE_HZ = 100.0
_ACC = tuple(f"accelerometer_m_s2[{i}]" for i in range(3))
_GYRO = tuple(f"gyro_rad[{i}]" for i in range(3))
_U = tuple(f"control[{i}]" for i in range(4))
IDENTIFY_NEEDS: dict[str, tuple[str, ...]] = {
    "actuator_motors": _U,
    "sensor_combined": _GYRO + _ACC,
    "vehicle_attitude": tuple(f"q[{i}]" for i in range(4)),
    "vehicle_local_position": ("vx", "vy", "vz"),
    "vehicle_land_detected": ("landed",),
}
#: PX4's Quad X rotor positions (CA_ROTORi_PX, CA_ROTORi_PY signs): 1 front right, 2 rear left,
#: 3 front left, 4 rear right, the motor order of quadgen's mixer (eq 5).
_QUAD_X_SIGNS = ((1, 1), (-1, -1), (1, -1), (-1, 1))


@dataclass
class IdentData:
    """Fit data on the grid ``t`` (s since the log's start), all (n, k) arrays."""

    t: np.ndarray
    dt: float
    u: np.ndarray
    omega: np.ndarray
    f: np.ndarray
    q: np.ndarray
    eta: np.ndarray
    v: np.ndarray
    valid: np.ndarray
    windows: np.ndarray          # (n_windows, samples per window) indices into t
    segment: Segment
    sources: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def used_s(self) -> float:
        """Seconds of flight in the windows."""
        return float(self.windows.size * self.dt)


def check_vehicle(log: FlightLogFile) -> None:
    """LogError unless the log is of a four-motor multicopter in PX4's Quad X layout."""
    if log.is_vtol():
        raise LogError(f"{log.path}: identify fits quadgen's Quad-X quadrotor plant; this log is of a "
                       f"{log.vehicle_description()}, whose lift motors share the airframe with wings and a pusher")
    mt = log.mav_type()
    if mt is not None and mt != 2:
        raise LogError(f"{log.path}: identify fits quadgen's Quad-X quadrotor plant; this log is of a "
                       f"{log.vehicle_description()}")
    p = log.params()
    count = p.get("CA_ROTOR_COUNT")
    if count is not None and int(count) != 4:
        raise LogError(f"{log.path}: CA_ROTOR_COUNT is {int(count)}: identify fits a four-motor Quad X")
    for i, (sx, sy) in enumerate(_QUAD_X_SIGNS):
        px, py = p.get(f"CA_ROTOR{i}_PX"), p.get(f"CA_ROTOR{i}_PY")
        if px is not None and py is not None and (np.sign(px) != sx or np.sign(py) != sy):
            raise LogError(f"{log.path}: rotor {i + 1} sits at (CA_ROTOR{i}_PX, PY) = ({px:g}, {py:g}) m: not "
                           "PX4's Quad X motor order (1 front right, 2 rear left, 3 front left, 4 rear right)")


def _rate(t: np.ndarray, seg: Segment) -> float:
    inside = t[(t >= seg.start) & (t <= seg.end)]
    if inside.size < 2:
        return 0.0
    return float(1.0 / np.median(np.diff(inside)))


def _windows(valid: np.ndarray, length: int) -> np.ndarray:
    """Consecutive runs of valid samples cut into pieces of ``length`` (shorter remainders dropped)."""
    idx = np.nonzero(valid)[0]
    if idx.size == 0:
        return np.zeros((0, length), dtype=np.intp)
    runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
    pieces = [r[s:s + length] for r in runs for s in range(0, r.size - length + 1, length)]
    return np.array(pieces, dtype=np.intp).reshape(-1, length)


def prepare(log: FlightLogFile, window: Segment, margin_s: float = 1.0, window_s: float = 1.0) -> IdentData:
    """The fit data of the flight in ``window``; LogError naming what the log lacks."""
    check_vehicle(log)
    log.require(IDENTIFY_NEEDS, "identify")
    seg = flight_segment(log, window)
    mot = signals.motors(log)
    if mot.values.shape[1] != 4:
        raise LogError(f"{log.path}: actuator_motors carries {mot.values.shape[1]} motors: identify fits four")
    t_sc = log.times("sensor_combined")
    rates = {"actuator_motors": _rate(mot.t, seg), "sensor_combined": _rate(t_sc, seg)}
    slow = {k: r for k, r in rates.items() if r < MIN_RATE_HZ}
    if slow:
        got = ", ".join(f"{k} at {r:.1f} Hz" for k, r in slow.items())
        raise LogError(f"{log.path}: identify needs the motor commands and the IMU at {MIN_RATE_HZ:.0f} Hz or more "
                       f"(the motor time constant is tens of ms); this log has {got}. Log with SDLOG_PROFILE's "
                       "high-rate bit (16) or system-identification bit (8) set")
    dt = 1.0 / rates["actuator_motors"]
    t = uniform_grid(seg.start, seg.end, dt)
    u = hold(mot.t, mot.values, t, max_age=3 * dt)
    gap = ~np.all(np.isfinite(u), axis=1)
    # Commands are held across a gap (the lag filter runs on), and the half second after it is left out.
    good = np.nonzero(~gap)[0]
    if good.size == 0:
        raise LogError(f"{log.path}: actuator_motors has no sample in the flight segment")
    u = np.clip(u[good[np.clip(np.searchsorted(good, np.arange(t.size), side="right") - 1, 0, None)]], 0.0, 1.0)
    after_gap = np.convolve(gap.astype(float), np.ones(max(1, int(0.5 / dt))), mode="full")[: t.size] > 0
    sc = log.data("sensor_combined")
    omega = interp_linear(t_sc, log.columns("sensor_combined", _GYRO), t, 3 * dt)
    rel = np.asarray(sc.get("accelerometer_timestamp_relative", np.zeros(t_sc.size)), dtype=float)
    rel = np.where(np.abs(rel) < 1e6, rel, 0.0)  # INT32_MAX marks "no accelerometer sample"
    f = interp_linear(t_sc + rel / 1e6, log.columns("sensor_combined", _ACC), t, 3 * dt)
    notes = []
    if {"accel_bias[0]", "accel_bias_valid"} <= log.fields("estimator_sensor_bias"):
        eb = log.data("estimator_sensor_bias")
        bias = log.columns("estimator_sensor_bias", [f"accel_bias[{i}]" for i in range(3)])
        bias[np.asarray(eb["accel_bias_valid"]) == 0] = 0.0
        b = hold(log.times("estimator_sensor_bias", "timestamp_sample"), bias, t)
        f = f - np.nan_to_num(b)
        notes.append("accelerometer corrected by the estimator's bias (estimator_sensor_bias)")
    att = signals.attitude(log)
    q = interp_quaternions(att.t, att.values, t, 5 * dt)
    v = interp_linear(log.times("vehicle_local_position", "timestamp_sample"),
                      log.columns("vehicle_local_position", ("vx", "vy", "vz")), t, 0.2)
    valid = flying_mask(log, t, margin_s) & ~after_gap
    for a in (omega, f, q, v):
        valid &= np.all(np.isfinite(a), axis=1)
    length = max(2, int(round(window_s / dt)))
    windows = _windows(valid, length)
    if windows.shape[0] < 5:
        raise LogError(f"{log.path}: only {windows.shape[0] * window_s:.0f} s of flight off the ground with every "
                       f"signal present (after a {margin_s} s margin at take-off and touchdown); identify needs "
                       "at least 5 s, better minutes of excited flight")
    q = np.where(np.isfinite(q), q, [1.0, 0.0, 0.0, 0.0])  # invalid samples: level (never fitted)
    return IdentData(t=t, dt=dt, u=u, omega=np.nan_to_num(omega), f=np.nan_to_num(f), q=q, eta=quat_to_euler_zyx(q),
                     v=np.nan_to_num(v), valid=valid, windows=windows, segment=seg,
                     sources={"u": mot.source, "omega": "sensor_combined.gyro_rad",
                              "f": "sensor_combined.accelerometer_m_s2", "attitude": att.source,
                              "velocity": "vehicle_local_position.vx/vy/vz"},
                     notes=notes)
