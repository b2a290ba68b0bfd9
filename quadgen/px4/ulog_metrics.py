"""The benchmark's figures from a PX4 flight log, on top of :mod:`quadgen.logs` (pyulog).

Reading, airborne segments, ||e_eta||, motor saturation are quadgen.logs' (one definition for the
``quadgen log`` command and this benchmark); this module adds what a mission run needs besides:

- attitude error over a window at the agent steps (``quadgen sitl`` samples the same way): e_eta =
  eta_r - eta, ZYX Euler angles of ``vehicle_attitude`` and of ``vehicle_attitude_setpoint.q_d``,
  yaw wrapped (eq 26's ||e_eta||);
- tilt: the angle between body z and world z, acos(R33);
- failsafes: rising edges of ``vehicle_status.failsafe``, each with the ``failsafe_flags`` that became
  true last before it (the cause) and PX4's log messages about it;
- disarms: ``vehicle_status.arming_state`` leaving ARMED, with the height above the ground armed on
  (SIH's ground truth where logged, else the estimate) and the land detector's verdict;
- loop rate: 1 / median interval of ``actuator_motors`` while airborne;
- loss of control: attitude failure detected, tilt beyond 60 degrees, flight termination;
- position error against a reference function (the mission's analytic reference).

Times: quadgen.logs counts seconds from the log's start; the mission records PX4 boot seconds (the
clock of MAVLink's time_boot_ms).  :func:`boot_s` and :func:`log_s` convert.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.logs import metrics as qm
from quadgen.logs import segments as qs
from quadgen.logs import signals
from quadgen.logs.errors import LogError
from quadgen.logs.reader import FlightLogFile, open_log
from quadgen.logs.resample import interp_quaternions
from quadgen.sim.engine.attitude import quat_to_euler_zyx, rotation_from_quat
from quadgen.sim.reference.angles import wrap

ARMED = 2                       # vehicle_status.arming_state
NAV_TERMINATION = 13
NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER", 5: "AUTO_RTL",
              10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD", 15: "STAB", 17: "AUTO_TAKEOFF",
              18: "AUTO_LAND", 19: "AUTO_FOLLOW_TARGET", 20: "AUTO_PRECLAND", 21: "ORBIT"}
LOST_CONTROL_TILT_DEG = 60.0
IN_AIR_HEIGHT_M = 0.3
TOPICS = ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_status", "vehicle_land_detected",
          "actuator_armed", "actuator_motors", "failsafe_flags", "failure_detector_status",
          "vehicle_local_position", "vehicle_local_position_groundtruth", "trajectory_setpoint",
          "vehicle_attitude_groundtruth", "vehicle_angular_velocity", "vehicle_angular_velocity_groundtruth")

__all__ = ["LogError", "TOPICS", "flight_summary", "load", "window_attitude_error", "position_errors"]


def load(path: Path | str, topics: Iterable[str] = TOPICS) -> FlightLogFile:
    """The ULog at ``path`` (only ``topics``); LogError for a missing, foreign or unreadable file."""
    return open_log(path, list(topics))


def boot_s(log: FlightLogFile, t_log: np.ndarray | float) -> np.ndarray | float:
    return t_log + log.t0_us / 1e6


def log_s(log: FlightLogFile, t_boot: np.ndarray | float) -> np.ndarray | float:
    return t_boot - log.t0_us / 1e6


def nav_name(n: int | np.integer) -> str:
    return NAV_STATES.get(int(n), str(int(n)))


def held(log: FlightLogFile, topic: str, key: str, t: np.ndarray) -> np.ndarray:
    """``topic.key`` held from each sample to the next at log times ``t``; NaN before the first."""
    ts, val = log.times(topic), np.asarray(log.data(topic)[key], dtype=float)
    i = np.searchsorted(ts, t, side="right") - 1
    return np.where(i >= 0, val[np.clip(i, 0, None)], np.nan)


# -- figures ----------------------------------------------------------------------------------------
def window_attitude_error(log: FlightLogFile, window_boot: tuple[float, float], period_s: float) -> np.ndarray:
    """||e_eta|| (rad) at the agent steps (every ``period_s``) of a window given in PX4 boot seconds;
    steps without a valid estimate or a fresh reference are left out."""
    a, b = (float(log_s(log, t)) for t in window_boot)
    grid = qm.agent_grid([qs.Segment(a, b)], period_s)
    e, _, _ = qm.attitude_errors(log, grid.t)
    n = np.linalg.norm(e, axis=1)
    return n[np.isfinite(n)]


def rmse(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else None


def tilt_deg(q: np.ndarray) -> np.ndarray:
    """Angle between body z and world z (deg) of quaternions [w, x, y, z] (n, 4)."""
    return np.degrees(np.arccos(np.clip(rotation_from_quat(q)[:, 2, 2], -1.0, 1.0)))


def max_tilt_deg(log: FlightLogFile, spans: list[qs.Segment]) -> float | None:
    att = signals.attitude(log)
    m = qs.mask_of(spans, att.t)
    return float(np.nanmax(tilt_deg(att.values[m]))) if m.any() else None


def loop_rate_hz(log: FlightLogFile, spans: list[qs.Segment], topic: str = "actuator_motors") -> float | None:
    """1 / median interval of ``topic`` in ``spans``: the rate the controller runs at when the topic is
    logged unthrottled (SDLOG_PROFILE high rate); a skipped sample does not lower it (the mean rate,
    samples per second, is quadgen.logs' ``motor_saturation(...)["rate_hz"]``)."""
    if not log.has(topic):
        return None
    t = log.times(topic)
    t = t[qs.mask_of(spans, t)]
    return float(1.0 / np.median(np.diff(t))) if t.size > 2 else None


def nav_states(log: FlightLogFile) -> list[dict[str, Any]]:
    t, nav = log.times("vehicle_status"), np.asarray(log.data("vehicle_status")["nav_state"], dtype=int)
    keep = np.r_[True, nav[1:] != nav[:-1]]
    return [{"t": round(float(boot_s(log, ti)), 2), "nav_state": nav_name(n)}
            for ti, n in zip(t[keep], nav[keep], strict=True)]


def _flag_fields(log: FlightLogFile) -> list[str]:
    d = log.data("failsafe_flags")
    return [k for k, v in d.items() if k != "timestamp" and not k.startswith("mode_req") and v.dtype.kind in "iub"]


def _cause(log: FlightLogFile, te: float) -> list[str]:
    """The failsafe_flags true at log time ``te``, those raised in the 10 s before it first."""
    if not log.has("failsafe_flags"):
        return []
    d, ft = log.data("failsafe_flags"), log.times("failsafe_flags")
    j = int(np.searchsorted(ft, te + 0.05, side="right")) - 1
    if j < 0:
        return []
    raised = []
    for k in _flag_fields(log):
        v = np.asarray(d[k]).astype(bool)
        if v[j]:
            rise = np.nonzero(v[: j + 1] & ~np.r_[False, v[:j]])[0]
            raised.append((float(ft[rise[-1]]) if rise.size else -np.inf, k))
    recent = [k for tr, k in raised if tr >= te - 10.0]
    return recent or [k for _, k in raised]


def failsafes(log: FlightLogFile) -> list[dict[str, Any]]:
    """Each time PX4's failsafe state machine engaged: time (boot s), nav state, cause, PX4's messages."""
    st, t = log.data("vehicle_status"), log.times("vehicle_status")
    fs = np.asarray(st["failsafe"]).astype(bool)
    out = []
    for i in np.nonzero(fs & ~np.r_[False, fs[:-1]])[0]:
        te = float(t[i])
        msgs = [m.message.strip() for m in log.ulog.logged_messages
                if abs((m.timestamp - log.t0_us) / 1e6 - te) <= 1.5 and "ailsafe" in m.message]
        out.append({"t": round(float(boot_s(log, te)), 2), "nav_state": nav_name(st["nav_state"][i]),
                    "cause": _cause(log, te), "messages": msgs[:4]})
    return out


def height_above_ground(log: FlightLogFile) -> tuple[np.ndarray, np.ndarray] | None:
    """(log t, height) above the ground armed on: SIH's ground truth if logged, else the estimate."""
    for name in ("vehicle_local_position_groundtruth", "vehicle_local_position"):
        if log.has(name):
            t, z = log.times(name), np.asarray(log.data(name)["z"], dtype=float)
            arm = qs.armed_segments(log)
            z0 = float(np.interp(arm[0].start if arm else t[0], t, z))
            return t, z0 - z
    return None


def disarms(log: FlightLogFile) -> list[dict[str, Any]]:
    st, t = log.data("vehicle_status"), log.times("vehicle_status")
    armed = np.asarray(st["arming_state"]) == ARMED
    hag = height_above_ground(log)
    out = []
    for i in np.nonzero(~armed & np.r_[False, armed[:-1]])[0]:
        ti = float(t[i])
        h = float(np.interp(ti, *hag)) if hag else None
        landed = bool(held(log, "vehicle_land_detected", "landed", np.array([ti]))[0] == 1) \
            if log.has("vehicle_land_detected") else None
        in_air = (h is not None and h > IN_AIR_HEIGHT_M) or (h is None and landed is False)
        out.append({"t": round(float(boot_s(log, ti)), 2), "height_m": None if h is None else round(h, 3),
                    "land_detector_landed": landed, "in_air": bool(in_air),
                    "reason": int(st["latest_disarming_reason"][i]) if "latest_disarming_reason" in st else None})
    return out


def lost_control(log: FlightLogFile, spans: list[qs.Segment]) -> list[str]:
    """Why control was lost, if it was: attitude failure detected, tilt beyond 60 degrees, termination."""
    why = []
    if log.has("failure_detector_status"):
        fd = log.data("failure_detector_status")
        why += [f"failure detector: {k}" for k in ("fd_roll", "fd_pitch") if k in fd and np.any(fd[k])]
    tilt = max_tilt_deg(log, spans)
    if tilt is not None and tilt > LOST_CONTROL_TILT_DEG:
        why.append(f"tilt {tilt:.0f} deg")
    if np.any(np.asarray(log.data("vehicle_status")["nav_state"]) == NAV_TERMINATION):
        why.append("flight termination")
    return why


def local_positions(log: FlightLogFile, window_boot: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(boot times, (n, 3) NED estimate) of vehicle_local_position over a window (boot s)."""
    a, b = (float(log_s(log, t)) for t in window_boot)
    lp, t = log.data("vehicle_local_position"), log.times("vehicle_local_position")
    m = (t >= a) & (t <= b)
    p = np.column_stack([np.asarray(lp[k], dtype=float)[m] for k in "xyz"])
    return np.asarray(boot_s(log, t[m]), dtype=float), p


def position_error_series(log: FlightLogFile, ref: Callable[[np.ndarray], np.ndarray],
                          window_boot: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(boot times, distance of the estimate to ``ref(boot t) -> (n, 3)``) over a window (boot s);
    samples where the reference is not finite (PX4 set no position) are left out."""
    tb, p = local_positions(log, window_boot)
    e = np.linalg.norm(p - ref(tb), axis=1)
    m = np.isfinite(e)
    return tb[m], e[m]


def setpoint_reference(log: FlightLogFile) -> Callable[[np.ndarray], np.ndarray]:
    """PX4's own position setpoint (``trajectory_setpoint.position``, held) as a reference of boot
    times, (n, 3) NED: what the controller was asked to hold in every mode; NaN where PX4 set only a
    velocity (take-off, landing)."""
    def ref(tb: np.ndarray) -> np.ndarray:
        t = log_s(log, np.asarray(tb, dtype=float))
        return np.column_stack([held(log, "trajectory_setpoint", f"position[{i}]", t) for i in range(3)])
    return ref


def time_within(t: np.ndarray, e: np.ndarray, t_switch: float, radius_m: float,
                first: bool = False) -> float | None:
    """Seconds from ``t_switch`` until ``e`` enters ``radius_m`` for good, or with ``first`` for the
    first time (None: not by the end)."""
    if e.size == 0:
        return None
    if first:
        inside = np.nonzero(e < radius_m)[0]
        return None if inside.size == 0 else max(0.0, float(t[int(inside[0])] - t_switch))
    outside = np.nonzero(e >= radius_m)[0]
    if outside.size == 0:
        return max(0.0, float(t[0] - t_switch))
    last = int(outside[-1])
    return None if last == e.size - 1 else float(t[last + 1] - t_switch)


def position_errors(log: FlightLogFile, ref: Callable[[np.ndarray], np.ndarray], window_boot: tuple[float, float],
                    origin_boot: float | None = None) -> dict[str, float | None]:
    """Max and RMS distance to ``ref(boot t) -> (n, 3)`` (PX4 local NED) over a window (boot s): of the
    estimate (what the controller tracks) and of SIH's ground truth moved into the estimate's frame by
    the estimate - truth offset at ``origin_boot`` (e.g. take-off)."""
    a, b = (float(log_s(log, t)) for t in window_boot)
    lp, t = log.data("vehicle_local_position"), log.times("vehicle_local_position")
    _, e = position_error_series(log, ref, window_boot)
    out: dict[str, float | None] = {"max_m": float(e.max()) if e.size else None, "rms_m": rmse(e)}
    if log.has("vehicle_local_position_groundtruth"):
        gt, tg = log.data("vehicle_local_position_groundtruth"), log.times("vehicle_local_position_groundtruth")
        to = a if origin_boot is None else float(log_s(log, origin_boot))
        off = np.array([np.interp(to, t, lp[k]) - np.interp(to, tg, gt[k]) for k in "xyz"])
        mg = (tg >= a) & (tg <= b)
        g = np.column_stack([np.asarray(gt[k], dtype=float)[mg] for k in "xyz"]) + off
        eg = np.linalg.norm(g - ref(boot_s(log, tg[mg])), axis=1)
        eg = eg[np.isfinite(eg)]
        out.update(max_true_m=float(eg.max()) if eg.size else None, rms_true_m=rmse(eg))
    return out


def correlation_time(t: np.ndarray, x: np.ndarray) -> float:
    """Lag (s) where the autocorrelation of ``x`` (sampled at times ``t``) first falls below 1/e."""
    x = x - x.mean()
    if x.size < 3 or not np.any(x):
        return 0.0
    f = np.fft.rfft(x, 2 * x.size)                 # autocorrelation by FFT (zero-padded: not circular)
    ac = np.fft.irfft(f * np.conj(f))[: x.size]
    k = int(np.argmax(ac < ac[0] / np.e))
    return float(k * np.median(np.diff(t)))


def estimate_errors(log: FlightLogFile, spans: list[qs.Segment]) -> dict[str, list[float]] | None:
    """Standard deviation per axis, over ``spans``, of what the controller is given minus SIH's ground
    truth: position (m), velocity (m/s), attitude (ZYX, rad), body rates (rad/s), the mean (the EKF
    origin's offset) removed; and the correlation time (s) of each error but the attitude's.  None
    without ground truth (a log not from SIH)."""
    pairs = {"pos_m": ("vehicle_local_position", "vehicle_local_position_groundtruth", ("x", "y", "z")),
             "vel_mps": ("vehicle_local_position", "vehicle_local_position_groundtruth", ("vx", "vy", "vz")),
             "rate_rps": ("vehicle_angular_velocity", "vehicle_angular_velocity_groundtruth", ("xyz[0]", "xyz[1]",
                                                                                                "xyz[2]"))}
    if not all(log.has(n) for n in ("vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth",
                                    "vehicle_angular_velocity_groundtruth", "vehicle_angular_velocity")):
        return None
    out: dict[str, list[float]] = {}
    for key, (est, truth, cols) in pairs.items():
        tt = log.times(truth)
        tt = tt[qs.mask_of(spans, tt)]
        te, de, dt = log.times(est), log.data(est), log.data(truth)
        d = np.column_stack([np.interp(tt, te, de[c]) - np.interp(tt, log.times(truth), dt[c]) for c in cols])
        out[key] = [round(float(v), 4) for v in np.std(d, axis=0)]
        out[key.split("_")[0] + "_corr_s"] = [round(correlation_time(tt, d[:, j]), 2) for j in range(3)]
    tt = log.times("vehicle_attitude_groundtruth")
    m = qs.mask_of(spans, tt)
    q_true = np.column_stack([np.asarray(log.data("vehicle_attitude_groundtruth")[f"q[{i}]"], float)
                              for i in range(4)])[m]
    att = signals.attitude(log)
    q_est = interp_quaternions(att.t, att.values, tt[m], qm.MAX_GAP_S)
    d = quat_to_euler_zyx(q_est) - quat_to_euler_zyx(q_true)
    d[:, 2] = wrap(d[:, 2])
    ok = np.all(np.isfinite(d), axis=1)
    out["att_rad"] = [round(float(v), 4) for v in np.std(d[ok], axis=0)]
    return out


def flight_summary(log: FlightLogFile) -> dict[str, Any]:
    """The per-run figures that need no mission timeline (the whole flight)."""
    arm = qs.armed_segments(log)
    air = qs.airborne_segments(log) if log.has("vehicle_land_detected") else []
    try:
        sat = qm.motor_saturation(log, air)
    except LogError as exc:           # no actuator_motors (older PX4), or none while airborne
        sat = {"share_any": None, "rate_hz": None, "note": str(exc)}
    dis = disarms(log)
    hag = height_above_ground(log)
    final_h = float(hag[1][-1]) if hag else None
    last_armed = bool(np.asarray(log.data("vehicle_status")["arming_state"])[-1] == ARMED)
    why = lost_control(log, air)
    return {
        "armed_s": round(qs.total_s(arm), 2),
        "airborne_s": round(qs.total_s(air), 2) if log.has("vehicle_land_detected") else None,
        "max_tilt_deg": _round(max_tilt_deg(log, air), 2),
        "saturated_share": _round(sat["share_any"], 4),
        "rate_hz": _round(loop_rate_hz(log, air), 1),
        "rate_mean_hz": _round(sat["rate_hz"], 1),
        "failsafes": failsafes(log),
        "disarms": dis,
        "disarmed_in_air": any(d["in_air"] for d in dis),
        "lost_control": bool(why),
        "lost_control_reasons": why,
        "landed_and_disarmed": bool(dis) and not last_armed and not dis[-1]["in_air"]
        and (final_h is None or final_h < IN_AIR_HEIGHT_M),
        "nav_states": nav_states(log),
        "estimate_errors": estimate_errors(log, air),
        "saturation": {k: v for k, v in sat.items() if k in ("share_upper", "share_lower", "samples", "note")},
    }


def _round(x: float | None, n: int) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), n)
