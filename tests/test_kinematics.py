"""W W^-1 = I, R orthonormal with det 1, allocation inverse, wrap, guarded W^-1."""

from __future__ import annotations

import casadi as ca
import numpy as np

from quadgen.model import kinematics

ETA = ca.SX.sym("eta", 3)
F_R = ca.Function("R", [ETA], [kinematics.rotation(ETA)])
F_W = ca.Function("W", [ETA], [kinematics.euler_rate_matrix(ETA)])
F_WI = ca.Function("Wi", [ETA], [kinematics.euler_rate_matrix_inv(ETA)])
F_WIG = ca.Function("Wig", [ETA], [kinematics.euler_rate_matrix_inv_guarded(ETA)])


LIM = np.radians(85)


def _random_eta(rng, n=500, lim=LIM):
    return np.column_stack([rng.uniform(-lim, lim, n), rng.uniform(-lim, lim, n), rng.uniform(-np.pi, np.pi, n)])


def test_w_times_w_inverse_is_identity():
    for eta in _random_eta(np.random.default_rng(0)):
        np.testing.assert_allclose(np.array(F_W(eta)) @ np.array(F_WI(eta)), np.eye(3), atol=1e-9)


def test_rotation_orthonormal_det_one():
    for eta in _random_eta(np.random.default_rng(1)):
        r = np.array(F_R(eta))
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(r) - 1) < 1e-12


def test_rotation_is_zyx():
    phi, theta, psi = 0.3, -0.2, 1.1
    rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    ry = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    np.testing.assert_allclose(np.array(F_R([phi, theta, psi])), rz @ ry @ rx, atol=1e-15)


def test_w_matches_body_rates_from_rotation_derivative():
    # omega_B = W eta_dot must equal the vee of R^T R_dot
    rng = np.random.default_rng(2)
    for eta in _random_eta(rng, 50):
        eta_dot = rng.normal(size=3)
        h = 1e-6
        rdot = (np.array(F_R(eta + h * eta_dot)) - np.array(F_R(eta - h * eta_dot))) / (2 * h)
        s = np.array(F_R(eta)).T @ rdot
        omega = np.array([s[2, 1], s[0, 2], s[1, 0]])
        np.testing.assert_allclose(np.array(F_W(eta)) @ eta_dot, omega, atol=1e-6)


def test_guarded_inverse_is_finite_at_singularity():
    for theta in (np.pi / 2, -np.pi / 2):
        assert np.all(np.isfinite(np.array(F_WIG([0.3, theta, 0.0]))))


def test_allocation_inverse_is_identity(model):
    rng = np.random.default_rng(3)
    for _ in range(200):
        t = rng.uniform(0, 8.43, 4)
        u = np.array(model["allocation"](t)).ravel()
        back = np.array(model["motor_thrusts"](u[0], u[1:])).ravel()
        np.testing.assert_allclose(back, t, atol=1e-12)


def test_wrap_angle():
    a = ca.SX.sym("a")
    f = ca.Function("w", [a], [kinematics.wrap_angle(a)])
    cases = [(np.pi, np.pi), (-np.pi, np.pi), (3 * np.pi / 2, -np.pi / 2), (0.1, 0.1), (-7.0, -7 + 2 * np.pi)]
    for v, expected in cases:
        assert abs(float(f(v)) - expected) < 1e-12
