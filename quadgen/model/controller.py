"""Cascaded controller of section 2.2: outer loop (eqs 9-11), inner PD on Euler rates with a filtered
derivative (eq 13), feedback linearisation (eq 12), mixing and PWM; one discrete step at the
controller rate with its state explicit.

Filtered derivative: k_D N s / (s + N) discretised by backward Euler at dt.  With filter state z,
z_k = (z_{k-1} + N dt u_k) / (1 + N dt) and D_k = N (u_k - z_k).  The outer loop differentiates the
measured part of its rate error (u = -k_P1 p - p_dot, setpoint weight 0: a position step does not kick
the attitude reference); the inner loop differentiates the full Euler-rate error of eq (13).
"""

from __future__ import annotations

import casadi as ca

from quadgen.model import dynamics
from quadgen.model.constants import Consts
from quadgen.model.kinematics import (
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_rate_matrix_inv_guarded,
    wrap_angle,
)

#: Smallest cos(phi) cos(theta) used by the altitude law eq (9) (about 84 degrees of tilt).
TILT_COS_MIN = 0.1


def filtered_derivative(u: ca.SX, z_prev: ca.SX, c: Consts) -> tuple[ca.SX, ca.SX]:
    """Backward-Euler N s/(s+N) of u: returns (derivative, next filter state)."""
    z = (z_prev + c.N * c.dt * u) / (1 + c.N * c.dt)
    return c.N * (u - z), z


def outer_loop(x: ca.SX, ref: ca.SX, gains: ca.SX, zf: ca.SX, c: Consts) -> dict[str, ca.SX]:
    """Eqs (9)-(11): altitude law -> tau_T, T; x-y laws -> (phi_r, theta_r) = F_B*^-1 V_xy."""
    kp1z, kp2z, kp1xy, kp2xy, kdxy = gains[0], gains[1], gains[2], gains[3], gains[4]
    pos, vel, phi, theta, psi = x[0:3], x[3:6], x[6], x[7], x[8]
    e_xd = kp1xy * (ref[0] - pos[0]) - vel[0]
    e_yd = kp1xy * (ref[1] - pos[1]) - vel[1]
    e_zd = kp1z * (ref[2] - pos[2]) - vel[2]
    d_x, zx = filtered_derivative(-kp1xy * pos[0] - vel[0], zf[0], c)
    d_y, zy = filtered_derivative(-kp1xy * pos[1] - vel[1], zf[1], c)
    v_x = kp2xy * e_xd + kdxy * d_x
    v_y = kp2xy * e_yd + kdxy * d_y
    v_z = kp2z * e_zd
    tilt = ca.fmax(ca.cos(phi) * ca.cos(theta), TILT_COS_MIN)
    tau_t = 1 - c.m / (4 * c.Tmax * tilt) * (-c.g + v_z)          # eq (9)
    total = 4 * c.Tmax * (tau_t - 1)                                # eq (6)
    # F_B* of eq (10) with T bounded away from zero (a free-fall command keeps a finite reference).
    t_pos = ca.fmin(ca.fmax(total, 0.05 * c.m * c.g), 4 * c.Tmax)
    s, co = ca.sin(psi), ca.cos(psi)
    phi_r = -(c.m / t_pos) * (s * v_x - co * v_y)
    theta_r = -(c.m / t_pos) * (co * v_x + s * v_y)
    phi_r = ca.fmin(ca.fmax(phi_r, -c.tilt_max), c.tilt_max)
    theta_r = ca.fmin(ca.fmax(theta_r, -c.tilt_max), c.tilt_max)
    return {"tau_T": tau_t, "T_total": total, "phi_r": phi_r, "theta_r": theta_r, "zf": ca.vertcat(zx, zy)}


def inner_loop(eta: ca.SX, eta_dot: ca.SX, eta_r: ca.SX, gains: ca.SX, zf: ca.SX, c: Consts) -> dict[str, ca.SX]:
    """Eq (13): PD on Euler rates with filtered derivative -> virtual control v."""
    kp1a, kp1y, kp2a, kp2y, kda = gains[5], gains[6], gains[7], gains[8], gains[9]
    e_eta = ca.vertcat(eta_r[0] - eta[0], eta_r[1] - eta[1], wrap_angle(eta_r[2] - eta[2]))
    e_rate = ca.vertcat(kp1a * e_eta[0], kp1a * e_eta[1], kp1y * e_eta[2]) - eta_dot
    d_phi, z_phi = filtered_derivative(e_rate[0], zf[0], c)
    d_theta, z_theta = filtered_derivative(e_rate[1], zf[1], c)
    v = ca.vertcat(kp2a * e_rate[0] + kda * d_phi, kp2a * e_rate[1] + kda * d_theta, kp2y * e_rate[2])
    return {"v": v, "e_eta": e_eta, "zf": ca.vertcat(z_phi, z_theta)}


def feedback_linearization(eta: ca.SX, eta_dot: ca.SX, omega: ca.SX, v: ca.SX, c: Consts) -> ca.SX:
    """Eq (12) in its Newton-Euler form: M_B = I (W v + W_dot eta_dot) + omega x (I omega).

    With omega = W eta_dot this is the same torque as W^-T [J v + C eta_dot] (J = W^T I W, C its
    Coriolis matrix), and applied to the plant it gives eta_dd = v exactly."""
    inertia = c.inertia()
    w = euler_rate_matrix(eta)
    w_dot = euler_rate_matrix_dot(eta, eta_dot)
    return ca.mtimes(inertia, ca.mtimes(w, v) + ca.mtimes(w_dot, eta_dot)) + ca.cross(
        omega, ca.mtimes(inertia, omega)
    )


def euler_lagrange_matrices(eta: ca.SX, eta_dot: ca.SX, c: Consts) -> tuple[ca.SX, ca.SX]:
    """J(eta) = W^T I W and its Coriolis matrix C(eta, eta_dot) by Christoffel symbols."""
    e = ca.SX.sym("e", 3)  # differentiate on a pure symbol, then substitute eta
    w = euler_rate_matrix(e)
    jsym = ca.mtimes(w.T, ca.mtimes(c.inertia(), w))
    dj = [ca.substitute(ca.jacobian(jsym[:, k], e), e, eta) for k in range(3)]  # dj[k][i, l] = dJ[i,k]/de_l
    jmat = ca.substitute(jsym, e, eta)
    rows = []
    for i in range(3):
        row = []
        for j in range(3):
            cij = 0
            for k in range(3):
                cij += 0.5 * (dj[j][i, k] + dj[k][i, j] - dj[k][j, i]) * eta_dot[k]
            row.append(cij)
        rows.append(ca.horzcat(*row))
    return jmat, ca.vertcat(*rows)


def feedback_linearization_el(eta: ca.SX, eta_dot: ca.SX, v: ca.SX, c: Consts) -> ca.SX:
    """Eq (12) as printed: M_B = W^-T [J v + C eta_dot] (Euler-Lagrange form)."""
    jmat, cmat = euler_lagrange_matrices(eta, eta_dot, c)
    w = euler_rate_matrix(eta)
    return ca.solve(w.T, ca.mtimes(jmat, v) + ca.mtimes(cmat, eta_dot))


def _sanitize(values: ca.SX, fallback: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Replace each non-finite element by its fallback; second output 1 where any was replaced."""
    out, flag = [], ca.SX(0)
    for i, vi in enumerate(ca.vertsplit(values)):
        ok = dynamics.is_finite(vi)
        out.append(ca.if_else(ok, vi, fallback[i]))
        flag = ca.fmax(flag, 1 - ok)
    return ca.vertcat(*out), flag


def controller_step(ctrl: ca.SX, x_meas: ca.SX, ref: ca.SX, gains: ca.SX, c: Consts) -> dict[str, ca.SX]:
    """One discrete controller step: outer loop, inner loop, feedback linearisation, mixer, PWM.

    Non-finite measurements never reach the motors: each measured value that is not finite is
    replaced by 0 and flagged; motor thrusts are saturated to [0, Tmax] (non-finite -> 0)."""
    x_safe, bad_x = _sanitize(x_meas, ca.DM.zeros(12))
    # A non-finite reference holds the measured position / yaw; a non-finite filter state restarts.
    ref_safe, bad_ref = _sanitize(ref, ca.vertcat(x_safe[0:3], x_safe[8]))
    ctrl, bad_ctrl = _sanitize(ctrl, ca.DM.zeros(4))
    bad_input = ca.fmax(bad_x, ca.fmax(bad_ref, bad_ctrl))
    ref = ref_safe
    eta, omega = x_safe[6:9], x_safe[9:12]
    eta_dot = ca.mtimes(euler_rate_matrix_inv_guarded(eta), omega)
    outer = outer_loop(x_safe, ref, gains, ctrl[0:2], c)
    eta_r = ca.vertcat(outer["phi_r"], outer["theta_r"], ref[3])
    inner = inner_loop(eta, eta_dot, eta_r, gains, ctrl[2:4], c)
    moments = feedback_linearization(eta, eta_dot, omega, inner["v"], c)
    raw = dynamics.motor_thrusts(outer["T_total"], moments, c)
    thrusts, saturated = dynamics.saturate_thrusts(raw, c)
    aux = ca.vertcat(
        dynamics.virtual_inputs(outer["T_total"], moments, c),
        outer["phi_r"], outer["theta_r"], inner["e_eta"], inner["v"],
        outer["T_total"], moments, dynamics.pwm(thrusts, c), saturated, bad_input,
    )
    return {"ctrl_next": ca.vertcat(outer["zf"], inner["zf"]), "T": thrusts, "aux": aux}
