"""Synthetic PX4 logs for the log tests: standard topics from arrays, and a flight of quadgen's own
closed loop logged the way PX4 logs at the control rate (known vehicle, motor lag and drag)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadgen.model import layout
from quadgen.model.params import Params
from quadgen.sim.engine.attitude import euler_zyx_to_quat
from tests.ulog_writer import Topic, write_ulog


def us(t_s: np.ndarray) -> np.ndarray:
    """Seconds -> integer microseconds."""
    return np.round(np.asarray(t_s, dtype=float) * 1e6).astype(np.uint64)


def attitude(t: np.ndarray, q: np.ndarray) -> Topic:
    return Topic("vehicle_attitude", [("float", "q", 4)], us(t), {"q": q})


def attitude_setpoint(t: np.ndarray, q_d: np.ndarray) -> Topic:
    return Topic("vehicle_attitude_setpoint", [("float", "q_d", 4)], us(t), {"q_d": q_d})


def local_position(t: np.ndarray, p: np.ndarray, v: np.ndarray) -> Topic:
    names = ("x", "y", "z", "vx", "vy", "vz")
    vals = np.column_stack([p, v])
    return Topic("vehicle_local_position", [("float", n, 0) for n in names], us(t),
                 {n: vals[:, i] for i, n in enumerate(names)})


def trajectory_setpoint(t: np.ndarray, p: np.ndarray, yaw: np.ndarray) -> Topic:
    return Topic("trajectory_setpoint", [("float", "position", 3), ("float", "yaw", 0)], us(t),
                 {"position": p, "yaw": yaw})


def motors(t: np.ndarray, u: np.ndarray) -> Topic:
    full = np.full((u.shape[0], 12), np.nan)
    full[:, : u.shape[1]] = u
    return Topic("actuator_motors", [("float", "control", 12)], us(t), {"control": full})


def armed(t: np.ndarray, state: np.ndarray) -> Topic:
    return Topic("actuator_armed", [("uint8_t", "armed", 0)], us(t), {"armed": state.astype(np.uint8)})


def land_detected(t: np.ndarray, landed: np.ndarray) -> Topic:
    s = landed.astype(np.uint8)
    return Topic("vehicle_land_detected", [("uint8_t", n, 0) for n in ("landed", "maybe_landed", "ground_contact")],
                 us(t), {"landed": s, "maybe_landed": s, "ground_contact": s})


def sensor_combined(t: np.ndarray, gyro: np.ndarray, acc: np.ndarray) -> Topic:
    return Topic("sensor_combined", [("float", "gyro_rad", 3), ("float", "accelerometer_m_s2", 3),
                                     ("int32_t", "accelerometer_timestamp_relative", 0)], us(t),
                 {"gyro_rad": gyro, "accelerometer_m_s2": acc,
                  "accelerometer_timestamp_relative": np.zeros(t.size, dtype=np.int32)})


def closed_loop_flight(params: Params, tau: float, drag_xy: float, drag_z: float, seed: int = 0,
                       seconds: float | None = None) -> dict[str, np.ndarray]:
    """quadgen's closed loop on the paper's task at the controller rate with a motor lag, linear drag
    and measurement noise (which the controller sees, as on a real vehicle): every controller step's
    time, true state, commanded thrust (before the lag) and specific force."""
    from quadgen.model import build
    from quadgen.sim.learning.env import make_flight

    flight = make_flight(params, "nominal", "paper", 1, "c")
    be = flight.backend
    dt = params.controller.dt
    n = flight.ref_table.shape[0] - 1 if seconds is None else int(round(seconds / dt))
    rng = np.random.default_rng(seed)
    sigma = np.zeros(layout.N_STATE)
    sigma[0:3], sigma[3:6], sigma[6:9], sigma[9:12] = 0.02, 0.05, 0.003, 0.03
    x = np.zeros((1, layout.N_STATE))
    hover = params.vehicle.m * params.vehicle.g / 4
    mot = np.full((1, 4), hover)
    ctrl = np.zeros((1, layout.N_CTRL))
    gains = params.gains.to_vector()[None]
    d = np.zeros((1, layout.N_DIST))
    d[0, layout.DIST.index("drag_xy")] = drag_xy
    d[0, layout.DIST.index("drag_z")] = drag_z
    lag = np.array([[-np.expm1(-dt / tau)]])
    xs, cmds, thrusts, noises = [], [], [], []
    for k in range(n):
        noise = (rng.standard_normal(layout.N_STATE) * sigma)[None]
        xs.append(x[0].copy())
        noises.append(noise[0])
        x, mot, ctrl, t_cmd, _ = be.closed_loop_step(x, mot, ctrl, flight.ref_table[k][None], gains, d, noise, lag)
        cmds.append(t_cmd[0].copy())
        thrusts.append(mot[0].copy())
    xs, cmds, thrusts, noises = map(np.array, (xs, cmds, thrusts, noises))
    rhs = build(params)["plant_rhs"].map(n)
    xdot = np.asarray(rhs(xs.T, thrusts.T, np.repeat(d.T, n, axis=1))).T
    from quadgen.sim.engine.attitude import rotation_from_quat

    q = euler_zyx_to_quat(xs[:, 6:9])
    r = rotation_from_quat(q)
    force = np.einsum("nji,nj->ni", r, xdot[:, 3:6] - [0.0, 0.0, params.vehicle.g])
    return {"t": np.arange(n) * dt, "x": xs, "u": cmds / params.vehicle.Tmax, "force": force, "q": q,
            "noise": noises, "ref": flight.ref_table[:n]}


def write_closed_loop_log(path: Path, flight: dict[str, np.ndarray], params_log: dict[str, float | int],
                          accel_sigma: float = 0.3, seed: int = 1) -> Path:
    """The flight as a ULog at the controller rate: commands, raw IMU (gyro with the controller's
    noise, accelerometer with its own), attitude, velocity, arming and a land detector."""
    rng = np.random.default_rng(seed)
    t = flight["t"] + 1.0  # the log starts a second before the flight
    x, noise = flight["x"], flight["noise"]
    gyro = x[:, 9:12] + noise[:, 9:12]
    acc = flight["force"] + rng.standard_normal((t.size, 3)) * accel_sigma
    landed = x[:, 2] > -0.05
    t_state = np.concatenate([[0.0], t[::40]])
    state_idx = np.concatenate([[0], np.arange(0, t.size, 40)])
    topics = [
        motors(t, flight["u"]),
        sensor_combined(t, gyro, acc),
        attitude(t, flight["q"]),
        local_position(t, x[:, 0:3], x[:, 3:6]),
        armed(t_state, np.concatenate([[False], np.ones(state_idx.size - 1, dtype=bool)])),
        land_detected(t_state, np.concatenate([[True], landed[state_idx[1:]]])),
    ]
    return write_ulog(path, topics, params=params_log)
