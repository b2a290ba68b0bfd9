"""The standard PX4 signals a quadgen analysis uses, each from its topic, with a clear refusal.

Every function returns a :class:`Series` (times in seconds since the log's start, values in SI
units and quadgen's frames: NED, FRD, ZYX Euler angles) or raises LogError naming the missing topics
and fields.  Topics (PX4 v1.14 message definitions):

- attitude: ``vehicle_attitude.q`` (estimate, body FRD -> NED), at ``timestamp_sample``;
- attitude reference: ``vehicle_attitude_setpoint.q_d``, or ``roll_body, pitch_body, yaw_body`` in
  older logs;
- position and velocity: ``vehicle_local_position`` (x, y, z, vx, vy, vz, NED, m and m/s);
- position reference: ``trajectory_setpoint`` (position, yaw; NaN entries are "not controlled"),
  else ``vehicle_local_position_setpoint`` (x, y, z, yaw);
- motor commands: ``actuator_motors.control[i]`` (0 = stopped/idle, 1 = full thrust; PX4 v1.13+).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadgen.logs.errors import LogError
from quadgen.logs.reader import FlightLogFile
from quadgen.sim.engine.attitude import euler_zyx_to_quat, quat_to_euler_zyx

__all__ = [
    "ATTITUDE_NEEDS",
    "MOTOR_NEEDS",
    "POSITION_NEEDS",
    "Series",
    "attitude",
    "attitude_setpoint",
    "local_position",
    "motors",
    "position_setpoint",
]

_Q = tuple(f"q[{i}]" for i in range(4))
_QD = tuple(f"q_d[{i}]" for i in range(4))
_RPY = ("roll_body", "pitch_body", "yaw_body")
_POS = ("x", "y", "z", "vx", "vy", "vz")
_TSP = ("position[0]", "position[1]", "position[2]", "yaw")
_LPSP = ("x", "y", "z", "yaw")

ATTITUDE_NEEDS: dict[str, tuple[str, ...]] = {"vehicle_attitude": _Q, "vehicle_attitude_setpoint": _QD}
POSITION_NEEDS: dict[str, tuple[str, ...]] = {"vehicle_local_position": _POS[:3], "trajectory_setpoint": _TSP}
MOTOR_NEEDS: dict[str, tuple[str, ...]] = {"actuator_motors": ("control[0]",)}
#: Most motors an actuator_motors message carries.
MAX_MOTORS = 12


@dataclass(frozen=True)
class Series:
    """Samples of one signal: ``t`` (n,) in s since the log's start, ``values`` (n, k), ``source``."""

    t: np.ndarray
    values: np.ndarray
    source: str

    def __post_init__(self) -> None:
        if self.t.shape[0] != self.values.shape[0]:
            raise ValueError(f"{self.source}: {self.t.shape[0]} times for {self.values.shape[0]} samples")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)


def attitude(log: FlightLogFile) -> Series:
    """Unit quaternions [w, x, y, z] of the attitude estimate (vehicle_attitude, at timestamp_sample)."""
    log.require({"vehicle_attitude": _Q}, "the attitude")
    return Series(log.times("vehicle_attitude", "timestamp_sample"), log.columns("vehicle_attitude", _Q),
                  "vehicle_attitude.q")


def attitude_setpoint(log: FlightLogFile) -> Series:
    """ZYX Euler angles (phi_r, theta_r, psi_r) of the attitude reference (vehicle_attitude_setpoint).

    From the quaternion q_d (PX4 v1.12+), else from roll_body, pitch_body, yaw_body (older logs)."""
    have = log.fields("vehicle_attitude_setpoint")
    if not have:
        raise LogError(f"{log.path}: the attitude reference needs vehicle_attitude_setpoint, which the log "
                       "does not have (quadgen's own PX4 module publishes no attitude reference)")
    t = log.times("vehicle_attitude_setpoint")
    if all(k in have for k in _QD):
        q = log.columns("vehicle_attitude_setpoint", _QD)
        return Series(t, quat_to_euler_zyx(q), "vehicle_attitude_setpoint.q_d")
    if all(k in have for k in _RPY):
        eta = log.columns("vehicle_attitude_setpoint", _RPY)
        # Through the quaternion so that the angles take the same branches as the estimate's.
        return Series(t, quat_to_euler_zyx(euler_zyx_to_quat(eta)), "vehicle_attitude_setpoint.roll/pitch/yaw_body")
    raise LogError(f"{log.path}: the attitude reference needs vehicle_attitude_setpoint.q_d[0..3] (or "
                   "roll_body, pitch_body, yaw_body), which the log does not have")


def local_position(log: FlightLogFile) -> Series:
    """Position and velocity estimate (n, 6): x, y, z (m), vx, vy, vz (m/s), NED, at timestamp_sample
    where logged.  A velocity not in the log is NaN."""
    log.require({"vehicle_local_position": _POS[:3]}, "the position")
    have = log.fields("vehicle_local_position")
    d = log.data("vehicle_local_position")
    cols = [np.asarray(d[k], dtype=float) if k in have else np.full(len(d["x"]), np.nan) for k in _POS]
    return Series(log.times("vehicle_local_position", "timestamp_sample"), np.column_stack(cols),
                  "vehicle_local_position")


def position_setpoint(log: FlightLogFile) -> Series:
    """Position and yaw reference (n, 4): x_r, y_r, z_r (m, NED), psi_r (rad); NaN = not controlled.

    From trajectory_setpoint (what the position controller tracks), else from
    vehicle_local_position_setpoint (the position controller's output, in older logs)."""
    if log.has("trajectory_setpoint") and all(k in log.fields("trajectory_setpoint") for k in _TSP):
        return Series(log.times("trajectory_setpoint"), log.columns("trajectory_setpoint", _TSP),
                      "trajectory_setpoint")
    if log.has("vehicle_local_position_setpoint") and all(
            k in log.fields("vehicle_local_position_setpoint") for k in _LPSP):
        return Series(log.times("vehicle_local_position_setpoint"),
                      log.columns("vehicle_local_position_setpoint", _LPSP), "vehicle_local_position_setpoint")
    raise LogError(f"{log.path}: the position reference needs trajectory_setpoint (position[0..2], yaw) or "
                   f"vehicle_local_position_setpoint (x, y, z, yaw), which the log does not have"
                   f"{log.topic_set_note()}")


def motors(log: FlightLogFile) -> Series:
    """Normalised motor commands (n, k) of actuator_motors, k = the motors present (control[i] not
    NaN somewhere in the log); 0 is the lowest command, 1 full thrust."""
    if not log.has("actuator_motors"):
        if log.has("actuator_outputs"):
            raise LogError(
                f"{log.path}: motor commands need actuator_motors (PX4 v1.13 and later); this log has only "
                "actuator_outputs, raw PWM whose range and motor assignment depend on the output driver "
                "and mixer configuration of the time, so quadgen does not interpret it"
                + (" (and the vehicle is a VTOL, whose outputs mix lift motors, pusher and control surfaces)"
                   if log.is_vtol() else ""))
        log.require(MOTOR_NEEDS, "the motor commands")
    have = log.fields("actuator_motors")
    names = [f"control[{i}]" for i in range(MAX_MOTORS) if f"control[{i}]" in have]
    u = log.columns("actuator_motors", names)
    present = np.any(np.isfinite(u), axis=0)
    if not np.any(present):
        raise LogError(f"{log.path}: actuator_motors holds no motor command (every control[i] is NaN)")
    k = int(np.nonzero(present)[0].max()) + 1
    return Series(log.times("actuator_motors"), u[:, :k], f"actuator_motors.control[0..{k - 1}]")
