"""Quaternions and ZYX Euler angles (quadgen.sim.engine.attitude) against the model's R(eta) (eq 3)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from quadgen.logs.resample import hold, interp_linear, interp_quaternions, uniform_grid
from quadgen.model.kinematics import rotation
from quadgen.sim.engine.attitude import euler_zyx_to_quat, quat_to_euler_zyx, rotation_from_quat, unit_quaternions

_R = ca.Function("R", [eta := ca.SX.sym("eta", 3)], [rotation(eta)])


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_euler_of_a_quaternion_gives_the_models_rotation():
    q = _random_quats(500)
    eta = quat_to_euler_zyx(q)
    assert np.all(np.abs(eta[:, 1]) <= np.pi / 2 + 1e-12)
    for qi, ei in zip(q, eta, strict=True):
        np.testing.assert_allclose(np.array(_R(ei)), rotation_from_quat(qi), atol=1e-12)


def test_round_trip_and_sign_of_the_quaternion():
    eta = np.column_stack([np.linspace(-3, 3, 50), np.linspace(-1.5, 1.5, 50), np.linspace(3.1, -3.1, 50)])
    q = euler_zyx_to_quat(eta)
    np.testing.assert_allclose(quat_to_euler_zyx(q), eta, atol=1e-12)
    np.testing.assert_allclose(quat_to_euler_zyx(-q), eta, atol=1e-12)  # q and -q: one attitude


def test_frames_match_px4():
    # PX4: q = [w, x, y, z], body FRD -> NED.  A 90 degree yaw turns body x (forward) to east.
    q = euler_zyx_to_quat([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(rotation_from_quat(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    # Positive pitch raises the nose: body x gets a negative z (up in NED).
    q = euler_zyx_to_quat([0.0, 0.3, 0.0])
    assert (rotation_from_quat(q) @ [1.0, 0.0, 0.0])[2] < 0


def test_gimbal_lock_keeps_the_rotation():
    for theta in (np.pi / 2, -np.pi / 2):
        q = euler_zyx_to_quat([0.4, theta, 0.0])
        eta = quat_to_euler_zyx(q)
        np.testing.assert_allclose(np.array(_R(eta)), rotation_from_quat(q), atol=1e-7)


def test_bad_quaternions_become_nan():
    out = unit_quaternions([[0, 0, 0, 0], [np.nan, 1, 0, 0], [2, 0, 0, 0]])
    assert np.all(np.isnan(out[:2])) and np.allclose(out[2], [1, 0, 0, 0])


def test_resampling_marks_gaps_and_stale_setpoints():
    t = np.array([0.0, 0.1, 0.2, 1.5, 1.6])
    v = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    g = uniform_grid(0.0, 1.6, 0.05)
    assert g.size == 33 and g[-1] == 1.6
    lin = interp_linear(t, v, g, max_gap=0.5)
    assert lin[1] == 0.5 and np.isnan(lin[10]) and lin[-1] == 4.0
    held = hold(t, v, g, max_age=0.5)
    assert held[3] == 1.0 and held[8] == 2.0 and np.isnan(held[20]) and held[31] == 3.0
    assert np.isnan(hold(t, v, [-0.1])[0])
    # Quaternion samples on opposite hemispheres interpolate the short way (the same attitude).
    q = euler_zyx_to_quat([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]])
    q[1] *= -1
    mid = interp_quaternions([0.0, 1.0], q, [0.5])
    np.testing.assert_allclose(quat_to_euler_zyx(mid)[0], [0.1, 0.0, 0.0], atol=1e-3)
