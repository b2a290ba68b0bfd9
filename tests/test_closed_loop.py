"""Closed loop with the manual gains: position steps, and inner-loop poles against the analytic
characteristic polynomial of the PD with filtered derivative under exact feedback linearisation."""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.model import layout
from quadgen.model.selfcheck import closed_loop_jacobian, hover_trim
from tests.helpers import fly_casadi


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_one_metre_steps_settle(model, params, axis):
    x0 = np.zeros(12)
    x0[2] = -2.0
    ref = np.array([0.0, 0.0, -2.0, 0.0])
    ref[axis] += 1.0 if axis < 2 else -1.0  # x, y forward; z: climb one metre
    traj = fly_casadi(model, params, x0, ref, 10.0)
    final_err = np.abs(traj[axis, -400:] - ref[axis])  # the last second
    assert final_err.max() < 0.02, final_err.max()
    assert np.degrees(np.abs(traj[6:8]).max()) < 30.0


def _discrete_pd_filtered(kp1, kp2, kd, n_f, dt):
    """Exact sampled inner loop of one axis under feedback linearisation (linearised at hover).

    At hover W = I and the torque held over dt gives eta_dd = v exactly over the period (RK4 is exact
    for constant acceleration).  With state (eta, eta_dot, z) and r = 0:
        u_k   = -k_P1 eta_k - eta_dot_k                     (rate error, eq 13)
        z_k+  = (z_k + N dt u_k) / (1 + N dt)               (backward-Euler filter state)
        v_k   = k_P2 u_k + k_D N (u_k - z_k+)               (PD with filtered derivative)
        eta_k+1 = eta_k + dt eta_dot_k + dt^2/2 v_k,  eta_dot_k+1 = eta_dot_k + dt v_k
    """
    a = 1 + n_f * dt
    u = np.array([-kp1, -1.0, 0.0])
    zn = (np.array([0, 0, 1.0]) + n_f * dt * u) / a
    v = kp2 * u + kd * n_f * (u - zn)
    return np.array([
        [1, dt, 0] + dt**2 / 2 * v,
        [0, 1, 0] + dt * v,
        zn,
    ])


def test_inner_loop_poles_match_analytic(model, params):
    g, dt, n_f = params.gains, params.controller.dt, params.controller.derivative_filter_N
    jac = closed_loop_jacobian(model, params, hover_trim(model, params))
    s = layout.STATE
    for angle, rate, filt in (("phi", "p", "zf_phi"), ("theta", "q", "zf_theta")):
        idx = [s.index(angle), s.index(rate), 12 + layout.CTRL_STATE.index(filt)]
        got = np.sort_complex(np.linalg.eigvals(jac[np.ix_(idx, idx)]))
        want = np.sort_complex(np.linalg.eigvals(_discrete_pd_filtered(g.kP1_att, g.kP2_att, g.kD_att, n_f, dt)))
        np.testing.assert_allclose(got, want, atol=1e-9)
        # Continuous-time characteristic polynomial of the same loop (eta_dd = v, D = k_D N s/(s+N)):
        #   s^3 + (N + k_P2 + k_D N) s^2 + (k_P1 (k_P2 + k_D N) + k_P2 N) s + k_P1 k_P2 N
        # Its two slow roots are the discrete ones mapped by log(z)/dt (backward Euler bends the
        # fast filter pole, N dt = 0.25, so only the dominant pair is compared).
        kp1, kp2, kd = g.kP1_att, g.kP2_att, g.kD_att
        cont = np.roots([1, n_f + kp2 + kd * n_f, kp1 * (kp2 + kd * n_f) + kp2 * n_f, kp1 * kp2 * n_f])
        slow_c = np.sort(np.abs(cont))[:2]
        slow_d = np.sort(np.abs(np.log(got.astype(complex)) / dt))[:2]
        np.testing.assert_allclose(slow_d, slow_c, rtol=0.03)
    # yaw: no derivative term; e = k_P1 (r - psi) - psi_dot, v = k_P2 e  ->  s^2 + k_P2 s + k_P1 k_P2
    idx = [s.index("psi"), s.index("r")]
    a_yaw = np.array([[1 - dt**2 / 2 * g.kP2_psi * g.kP1_psi, dt - dt**2 / 2 * g.kP2_psi],
                      [-dt * g.kP2_psi * g.kP1_psi, 1 - dt * g.kP2_psi]])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(jac[np.ix_(idx, idx)])),
                               np.sort_complex(np.linalg.eigvals(a_yaw)), atol=1e-9)
    cont = np.roots([1, g.kP2_psi, g.kP1_psi * g.kP2_psi])
    got = np.linalg.eigvals(jac[np.ix_(idx, idx)]).astype(complex)
    np.testing.assert_allclose(np.sort(np.abs(np.log(got) / dt)), np.sort(np.abs(cont)), rtol=0.02)
