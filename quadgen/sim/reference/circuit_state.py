"""The analytic state of a take-off/circle/landing trajectory (the paper's task, quadgen.sim.reference.trajectories):
position, velocity and acceleration at any time, the feed-forward an Offboard setpoint stream carries
(the PX4 harness, quadgen/px4/reference.py, and quadgen sitl, quadgen/deploy/sitl_setpoints.py)."""

from __future__ import annotations

import math

import numpy as np

from quadgen.sim.reference.trajectories import CircuitTrajectory


def circuit_state(traj: CircuitTrajectory, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration (each (n, 3), NED) of ``traj`` at times ``t``.

    Right-hand derivatives at the corners; held (zero derivatives) outside [0, duration].
    """
    tt = np.atleast_1d(np.asarray(t, dtype=float))
    t1, t2, t3, t4, t5 = traj.phase_times
    pos = traj.reference(tt)[:, :3]
    w = 2.0 * math.pi * traj.turns / traj.circle_s
    on_circle = (tt >= t2) & (tt < t3)
    theta = w * (np.clip(tt, t2, t3) - t2)
    vel = np.zeros((tt.size, 3))
    acc = np.zeros((tt.size, 3))
    r = traj.radius_m
    vel[:, 0] = np.where(on_circle, r * w * np.cos(theta), 0.0)
    vel[:, 1] = np.where(on_circle, r * w * np.sin(theta), 0.0)
    acc[:, 0] = np.where(on_circle, -r * w * w * np.sin(theta), 0.0)
    acc[:, 1] = np.where(on_circle, r * w * w * np.cos(theta), 0.0)
    climb = (traj.end_altitude_m - traj.altitude_m) / traj.circle_s
    vel[:, 2] = np.select([(tt >= 0) & (tt < t1), on_circle, (tt >= t4) & (tt < t5)],
                          [-traj.altitude_m / traj.takeoff_s, -climb, traj.end_altitude_m / traj.landing_s], 0.0)
    return pos, vel, acc
