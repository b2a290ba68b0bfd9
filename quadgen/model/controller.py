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

from quadgen.model import dynamics, envelope, layout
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


def _valid(v: ca.SX, bound: float) -> ca.SX:
    """1 where v is finite and |v| <= bound (model/envelope.py), else 0 (NaN fails every comparison)."""
    return ca.fabs(v) <= bound


def _pick(ok: ca.SX, value: ca.SX, fallback: ca.SX | float) -> ca.SX:
    """value where ok, else fallback.  Every printer evaluates if_else as a select, so a NaN in the
    branch not taken never leaks (tests/test_codegen_equivalence.py feeds NaN)."""
    return ca.if_else(ok, value, fallback)


def _velocity_setpoints(x: ca.SX, ref: ca.SX, gains: ca.SX, c: Consts, x_ok: list[ca.SX]) -> dict[str, ca.SX]:
    """Velocity setpoints of the three position axes: k_P1 (p_r - p) + v_ff (eqs 9, 11 with PX4's
    feed-forward), each term dropped where its reference is NaN, limited to the configured speeds
    (xy by its norm, z to [-vel_max_up, vel_max_down] in NED).  ``ctrl[i]`` is 1 where axis i has a
    velocity loop at all (its position or its velocity reference given, and the velocity measured)."""
    kp1 = [gains[2], gains[2], gains[0]]
    p_terms, v_ff, ctrl = [], [], []
    for i in range(3):
        pos_ok = ca.logic_and(_valid(ref[i], envelope.REF_BOUND[i]), x_ok[i])
        vff_ok = _valid(ref[4 + i], envelope.REF_BOUND[4 + i])
        vel_ok = x_ok[3 + i]
        p_terms.append(_pick(pos_ok, kp1[i] * (ref[i] - x[i]), 0.0))
        v_ff.append(_pick(vff_ok, ref[4 + i], 0.0))
        ctrl.append(ca.logic_and(vel_ok, ca.logic_or(pos_ok, vff_ok)))
    # Braking limit of the horizontal position term: |k_P1 e| <= sqrt(2 a_brake |e|), the speed from
    # which a_brake stops the vehicle within the distance |e| left, so a long step arrives without
    # an overshoot the tilt limit cannot prevent (k_P1 e itself within 2 a_brake / k_P1^2 of the
    # setpoint: the linear loop there).  The paper's controller has a_brake large: the factor is 1.
    p_norm = ca.sqrt(p_terms[0] ** 2 + p_terms[1] ** 2 + 1e-12)
    brake = ca.fmin(1.0, ca.sqrt(2 * c.acc_brake_xy * p_norm / kp1[0]) / p_norm)
    vsp = [brake * p_terms[0] + v_ff[0], brake * p_terms[1] + v_ff[1], p_terms[2] + v_ff[2]]
    vsp = [ca.if_else(ctrl[i], vsp[i], 0.0) for i in range(3)]
    norm_xy = ca.sqrt(vsp[0] ** 2 + vsp[1] ** 2 + 1e-12)
    scale_xy = ca.fmin(1.0, c.vel_max_xy / norm_xy)
    vz = ca.fmin(ca.fmax(vsp[2], -c.vel_max_up), c.vel_max_down)
    return {"vsp": [scale_xy * vsp[0], scale_xy * vsp[1], vz], "ctrl": ctrl}


def outer_filter_input(x: ca.SX, gains: ca.SX, axis: int, pos_ok: ca.SX | float = 1.0) -> ca.SX:
    """The input u = -k_P1,xy p - v of the outer loop's filtered derivative on x (0) or y (1): the
    measured part of its rate error (setpoint weight 0); without a valid position, u = -v."""
    return _pick(pos_ok, -gains[2] * x[axis], 0.0) - x[3 + axis]


def outer_filter_rest(x: ca.SX, gains: ca.SX) -> ca.SX:
    """The outer filter states at rest for the measurement x: z = u (then D = N (u - z) = 0).  An
    invalid position or velocity, or a state beyond the filter envelope, restarts that filter at 0.
    The autopilot's first step and the simulator's reset start the filters here (no derivative kick
    when a flight starts away from the origin)."""
    out = []
    for i in range(2):
        valid = ca.logic_and(_valid(x[i], envelope.STATE_BOUND[i]), _valid(x[3 + i], envelope.STATE_BOUND[3 + i]))
        u = outer_filter_input(x, gains, i)
        out.append(ca.if_else(ca.logic_and(valid, _valid(u, envelope.CTRL_BOUND)), u, 0.0))
    return ca.vertcat(*out)


def _integrate(i_prev: ca.SX, rate: ca.SX, active: ca.SX, frozen: ca.SX, bound: ca.SX) -> ca.SX:
    """One backward step of a velocity-loop integrator: i + k_I e dt, clamped to [-bound, bound];
    held where the axis has no velocity loop (``active`` 0) or where moving would push further into
    a saturation (``frozen`` 1: conditional integration, the anti-windup of docs/controller.md)."""
    moved = ca.fmin(ca.fmax(i_prev + rate, -bound), bound)
    return ca.if_else(ca.logic_and(active, ca.logic_not(frozen)), moved, i_prev)


def outer_loop(x: ca.SX, ref: ca.SX, gains: ca.SX, zf: ca.SX, c: Consts,
               x_ok: list[ca.SX] | None = None, integ: ca.SX | None = None) -> dict[str, ca.SX]:
    """Eqs (9)-(11): altitude law -> tau_T, T; x-y laws -> (phi_r, theta_r) = F_B*^-1 V_xy.

    With PX4's reference semantics (layout.REF): the velocity error is e_d = v_sp - v with the limited
    setpoint of :func:`_velocity_setpoints`, and the acceleration feed-forward adds to V.  With the
    paper's reference (feed-forward zero, every element given) this is eqs (9)-(11) as printed.
    An axis without a velocity loop contributes only its acceleration feed-forward (0 if NaN).
    ``x_ok``: validity of the six position and velocity measurements (default: from x itself).

    Integral action (the deployable controller; k_I = 0 in the paper's, where it adds exactly 0):
    ``integ`` = (i_x, i_y, i_z), the integrators' accelerations, add to V_x, V_y, V_z; each moves by
    k_I e_d dt, stays within the anti-windup bounds int_max_xy / int_max_z and holds while the tilt
    reference is at its limit (x, y), while the collective is at 0 or at 4 Tmax in the direction of
    the move (z), while the velocity error is a transient's (k_P2 |e_d| above the bound: x, y by
    their norm, z), and beyond the tilt envelope (all three)."""
    kp2z, kp2xy, kdxy = gains[1], gains[3], gains[4]
    kiz, kixy = (gains[layout.GAINS.index(n)] for n in layout.INTEGRAL_GAINS)
    if integ is None:
        integ = ca.SX.zeros(3)
    vel, phi, theta, psi = x[3:6], x[6], x[7], x[8]
    if x_ok is None:
        x_ok = [_valid(x[i], envelope.STATE_BOUND[i]) for i in range(6)]
    sp = _velocity_setpoints(x, ref, gains, c, x_ok)
    vsp, ctrl = sp["vsp"], sp["ctrl"]
    e_xd = ca.if_else(ctrl[0], vsp[0] - vel[0], 0.0)
    e_yd = ca.if_else(ctrl[1], vsp[1] - vel[1], 0.0)
    e_zd = ca.if_else(ctrl[2], vsp[2] - vel[2], 0.0)
    acc_ff = [_pick(_valid(ref[7 + i], envelope.REF_BOUND[7 + i]), ref[7 + i], 0.0) for i in range(3)]
    # Filtered derivative of the measured part of the rate error (setpoint weight 0); it holds its
    # state (D = 0) on an axis without a velocity loop, and drops the position part without a position.
    d_out, z_out = [], []
    for i in range(2):
        u = outer_filter_input(x, gains, i, x_ok[i])
        d_i, z_i = filtered_derivative(ca.if_else(ctrl[i], u, zf[i]), zf[i], c)
        d_out.append(ca.if_else(ctrl[i], d_i, 0.0))
        z_out.append(ca.if_else(ctrl[i], z_i, zf[i]))
    v_x = kp2xy * e_xd + kdxy * d_out[0] + acc_ff[0] + integ[0]
    v_y = kp2xy * e_yd + kdxy * d_out[1] + acc_ff[1] + integ[1]
    v_z = kp2z * e_zd + acc_ff[2] + integ[2]
    tilt_raw = ca.cos(phi) * ca.cos(theta)
    tilt = ca.fmax(tilt_raw, TILT_COS_MIN)
    tau_t = 1 - c.m / (4 * c.Tmax * tilt) * (-c.g + v_z)          # eq (9)
    # Beyond the tilt envelope (more than about 84 degrees, or upside down) thrust would push the
    # vehicle towards the ground: the collective is cut and the mixer keeps only what the attitude
    # torques need, so the vehicle rights itself first (docs/controller.md, "Inverted attitude").
    total = ca.if_else(tilt_raw >= TILT_COS_MIN, 4 * c.Tmax * (tau_t - 1), 0.0)   # eq (6)
    # F_B* of eq (10) with T bounded away from zero (a free-fall command keeps a finite reference).
    t_pos = ca.fmin(ca.fmax(4 * c.Tmax * (tau_t - 1), 0.05 * c.m * c.g), 4 * c.Tmax)
    s, co = ca.sin(psi), ca.cos(psi)
    phi_r = -(c.m / t_pos) * (s * v_x - co * v_y)
    theta_r = -(c.m / t_pos) * (co * v_x + s * v_y)
    upright = tilt_raw >= TILT_COS_MIN
    tilt_limited = ca.logic_or(ca.fabs(phi_r) >= c.tilt_max, ca.fabs(theta_r) >= c.tilt_max)
    phi_r = ca.fmin(ca.fmax(phi_r, -c.tilt_max), c.tilt_max)
    theta_r = ca.fmin(ca.fmax(theta_r, -c.tilt_max), c.tilt_max)
    # Integrate only near the steady state the integrators are for: a velocity error beyond the one
    # whose proportional term spans the integrator's whole range (int_max / k_P2) is a transient,
    # which the integrator would only wind up on (and give back as an overshoot or a stall).
    transient_xy = (e_xd ** 2 + e_yd ** 2) * kp2xy ** 2 > c.int_max_xy ** 2
    transient_z = ca.fabs(e_zd) * kp2z > c.int_max_z
    i_xy_frozen = ca.logic_or(ca.logic_or(tilt_limited, transient_xy), ca.logic_not(upright))
    move_z = kiz * e_zd * c.dt
    # A negative move of i_z asks for more thrust (NED: V_z down), a positive one for less.
    i_z_frozen = ca.logic_or(ca.logic_or(ca.logic_not(upright), transient_z), ca.logic_or(
        ca.logic_and(total >= 4 * c.Tmax, move_z < 0), ca.logic_and(total <= 0, move_z > 0)))
    i_next = ca.vertcat(
        _integrate(integ[0], kixy * e_xd * c.dt, ctrl[0], i_xy_frozen, c.int_max_xy),
        _integrate(integ[1], kixy * e_yd * c.dt, ctrl[1], i_xy_frozen, c.int_max_xy),
        _integrate(integ[2], move_z, ctrl[2], i_z_frozen, c.int_max_z),
    )
    return {"tau_T": tau_t, "T_total": total, "phi_r": phi_r, "theta_r": theta_r,
            "zf": ca.vertcat(z_out[0], z_out[1]), "recover": ca.if_else(upright, 0.0, 1.0), "integ": i_next}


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


def _sanitize(values: ca.SX, fallback: ca.SX, bounds: tuple[float, ...] | float) -> tuple[ca.SX, ca.SX]:
    """Replace each invalid element (non-finite or beyond its bound) by its fallback; second output 1
    where any was replaced."""
    out, flag = [], ca.SX(0)
    for i, vi in enumerate(ca.vertsplit(values)):
        bound = bounds[i] if isinstance(bounds, tuple) else bounds
        ok = _valid(vi, bound)
        out.append(_pick(ok, vi, fallback[i]))
        flag = ca.logic_or(flag, ca.logic_not(ok))  # 0/1: a logic value (an int condition in C)
    return ca.vertcat(*out), flag


def controller_step(ctrl: ca.SX, x_meas: ca.SX, ref: ca.SX, gains: ca.SX, c: Consts) -> dict[str, ca.SX]:
    """One discrete controller step: outer loop, inner loop, feedback linearisation, mixer, PWM.

    Input validity is one rule (model/envelope.py): a measurement that is not finite or beyond its
    bound is replaced by 0 and flagged ``bad_input``; its axis drops the loops that need it (a
    position, a velocity).  A NaN reference element means "not controlled" (layout.REF); a finite
    reference beyond its bound counts as NaN and is flagged, and so is a reference that leaves an axis
    with nothing to control (its position, velocity and acceleration all NaN: PX4's invalid setpoint,
    e.g. an all-NaN reference).  The yaw reference falls back to the measured yaw (no yaw error).
    The mixer desaturates with attitude priority (:func:`dynamics.desaturate`): motor thrusts are
    always finite and within [0, Tmax]."""
    x_ok = [_valid(v, envelope.STATE_BOUND[i]) for i, v in enumerate(ca.vertsplit(x_meas))]
    x_safe, bad_x = _sanitize(x_meas, ca.DM.zeros(layout.N_STATE), envelope.STATE_BOUND)
    ref_elems = ca.vertsplit(ref)
    ref_bad = ca.SX(0)
    for i, r in enumerate(ref_elems):
        ref_bad = ca.logic_or(ref_bad, ca.fabs(r) > envelope.REF_BOUND[i])  # NaN compares false: not bad
    # An axis (x, y, z) with no valid position, velocity or acceleration reference (layout.REF): the
    # product of the three axes' counts of valid elements is 0 (small integers, exact in float).
    given = [sum(_valid(ref[j], envelope.REF_BOUND[j]) for j in (axis, 4 + axis, 7 + axis)) for axis in range(3)]
    ref_bad = ca.logic_or(ref_bad, given[0] * given[1] * given[2] == 0)
    ctrl, bad_ctrl = _sanitize(ctrl, ca.DM.zeros(layout.N_CTRL), envelope.CTRL_BOUND)
    bad_input = ca.logic_or(bad_x, ca.logic_or(ref_bad, bad_ctrl))
    eta, omega = x_safe[6:9], x_safe[9:12]
    eta_dot = ca.mtimes(euler_rate_matrix_inv_guarded(eta), omega)
    n_filter = len(layout.FILTER_STATE)
    outer = outer_loop(x_safe, ref, gains, ctrl[0:2], c, x_ok=x_ok[0:6], integ=ctrl[n_filter:])
    psi_r = _pick(_valid(ref[3], envelope.REF_BOUND[3]), ref[3], x_safe[8])
    eta_r = ca.vertcat(outer["phi_r"], outer["theta_r"], psi_r)
    inner = inner_loop(eta, eta_dot, eta_r, gains, ctrl[2:4], c)
    moments = feedback_linearization(eta, eta_dot, omega, inner["v"], c)
    thrusts, saturated = dynamics.desaturate(outer["T_total"], moments, c, raise_collective=outer["recover"])
    aux = ca.vertcat(
        dynamics.virtual_inputs(outer["T_total"], moments, c),
        outer["phi_r"], outer["theta_r"], inner["e_eta"], inner["v"],
        outer["T_total"], moments, dynamics.pwm(thrusts, c), saturated, bad_input,
    )
    return {"ctrl_next": ca.vertcat(outer["zf"], inner["zf"], outer["integ"]), "T": thrusts, "aux": aux}
