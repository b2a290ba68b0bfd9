"""Eq (12): the feedback-linearised rotational loop is exactly eta_dd = v; the Newton-Euler and
Euler-Lagrange forms agree, and an independent sympy derivation of J and C agrees with both."""

from __future__ import annotations

import casadi as ca
import numpy as np
import sympy as sp

from quadgen.model import kinematics, layout


def _random_states(n=1000, seed=0):
    rng = np.random.default_rng(seed)
    lim = np.radians(80)
    eta = np.column_stack([rng.uniform(-lim, lim, n), rng.uniform(-lim, lim, n), rng.uniform(-np.pi, np.pi, n)])
    return eta, rng.normal(scale=2.0, size=(n, 3)), rng.normal(scale=5.0, size=(n, 3))


def _w(eta):
    e = ca.SX.sym("e", 3)
    return np.array(ca.Function("W", [e], [kinematics.euler_rate_matrix(e)])(eta))


def _euler_acceleration(model):
    """eta_dd of the plant: d/dt (W^-1 omega) with omega_dot from plant_rhs (no W_dot formula used)."""
    x, t = ca.SX.sym("x", 12), ca.SX.sym("T", 4)
    xdot = model["plant_rhs"](x, t, ca.DM.zeros(layout.N_DIST))
    eta_dot = xdot[6:9]  # W^-1 omega
    eta_dd = ca.mtimes(ca.jacobian(eta_dot, x), xdot)  # chain rule along the motion
    return ca.Function("eta_dd", [x, t], [eta_dd])


def test_closed_rotational_loop_is_eta_dd_equals_v(model, params):
    eta_dd_of = _euler_acceleration(model)
    hover = params.vehicle.m * params.vehicle.g
    worst = 0.0
    for eta, eta_dot, v in zip(*_random_states(), strict=True):
        omega = _w(eta) @ eta_dot
        m_b = np.array(model["feedback_linearization"](eta, eta_dot, omega, v)).ravel()
        thrusts = np.array(model["motor_thrusts"](hover, m_b)).ravel()
        x = np.concatenate([[0, 0, -2, 0, 0, 0], eta, omega])
        worst = max(worst, np.max(np.abs(np.array(eta_dd_of(x, thrusts)).ravel() - v)))
    assert worst < 1e-9, worst


def test_newton_euler_and_euler_lagrange_forms_agree(model):
    for eta, eta_dot, v in zip(*_random_states(seed=1), strict=True):
        omega = _w(eta) @ eta_dot
        ne = np.array(model["feedback_linearization"](eta, eta_dot, omega, v)).ravel()
        el = np.array(model["feedback_linearization_el"](eta, eta_dot, v)).ravel()
        np.testing.assert_allclose(el, ne, rtol=1e-9, atol=1e-9)


def _sympy_euler_lagrange(ixx, iyy, izz):
    """J = W^T I W and C from the rotational Lagrangian L = 1/2 eta_dot^T J eta_dot (Christoffel)."""
    phi, theta, psi = sp.symbols("phi theta psi", real=True)
    dphi, dtheta, dpsi = sp.symbols("dphi dtheta dpsi", real=True)
    q, dq = [phi, theta, psi], sp.Matrix([dphi, dtheta, dpsi])
    w = sp.Matrix([
        [1, 0, -sp.sin(theta)],
        [0, sp.cos(phi), sp.sin(phi) * sp.cos(theta)],
        [0, -sp.sin(phi), sp.cos(phi) * sp.cos(theta)],
    ])
    j = w.T * sp.diag(ixx, iyy, izz) * w
    # Euler-Lagrange: d/dt dL/d(dq) - dL/dq = J q_dd + C q_d, with C by Christoffel symbols of J
    c = sp.zeros(3, 3)
    for i in range(3):
        for k in range(3):
            c[i, k] = sum(
                sp.Rational(1, 2) * (sp.diff(j[i, k], q[m]) + sp.diff(j[i, m], q[k]) - sp.diff(j[k, m], q[i])) * dq[m]
                for m in range(3)
            )
    # cross-check the Christoffel form against the Lagrangian directly
    lag = (dq.T * j * dq)[0] / 2
    ddq = sp.Matrix(sp.symbols("a0 a1 a2", real=True))
    # d/dt by the chain rule along (q, dq, ddq)
    dl_ddq = sp.Matrix([sp.diff(lag, dqq) for dqq in dq])
    ddt = dl_ddq.jacobian(q) * dq + dl_ddq.jacobian(dq) * ddq
    el_lhs = ddt - sp.Matrix([sp.diff(lag, qq) for qq in q])
    residual = sp.simplify(el_lhs - (j * ddq + c * dq))
    assert residual == sp.zeros(3, 1)
    args = [phi, theta, psi, dphi, dtheta, dpsi]
    return sp.lambdify(args, j, "numpy"), sp.lambdify(args, c, "numpy"), sp.lambdify([phi, theta, psi], w, "numpy")


def test_sympy_euler_lagrange_derivation_agrees(model, params):
    v = params.vehicle
    f_j, f_c, f_w = _sympy_euler_lagrange(v.Ixx, v.Iyy, v.Izz)
    for eta, eta_dot, vv in zip(*_random_states(seed=2), strict=True):
        args = (*eta, *eta_dot)
        w = np.array(f_w(*eta), dtype=float)
        m_el = np.linalg.solve(w.T, np.array(f_j(*args), float) @ vv + np.array(f_c(*args), float) @ eta_dot)
        m_ne = np.array(model["feedback_linearization"](eta, eta_dot, w @ eta_dot, vv)).ravel()
        np.testing.assert_allclose(m_ne, m_el, rtol=1e-9, atol=1e-9)
