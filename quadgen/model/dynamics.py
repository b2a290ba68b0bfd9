"""Newton-Euler plant (eqs 1-2, NED/FRD per docs/spec.md section 1), Quad-X mixer (eq 5), virtual inputs
(eq 6), PWM map, RK4 integration and ground contact.
"""

from __future__ import annotations

import casadi as ca

from quadgen.model.constants import Consts
from quadgen.model.kinematics import euler_rate_matrix_inv, rotation

SQRT2_2 = 0.7071067811865476
E3 = ca.DM([0.0, 0.0, 1.0])


def allocation(thrusts: ca.SX, c: Consts) -> ca.SX:
    """Eq (5): motor thrusts (PX4 Quad-X order) -> [T, M_p, M_q, M_r]."""
    t1, t2, t3, t4 = thrusts[0], thrusts[1], thrusts[2], thrusts[3]
    arm = SQRT2_2 * c.l
    return ca.vertcat(
        t1 + t2 + t3 + t4,
        arm * (t2 + t3 - t1 - t4),
        arm * (t1 + t3 - t2 - t4),
        c.cD_cL * (t1 + t2 - t3 - t4),
    )


def motor_thrusts(total: ca.SX, moments: ca.SX, c: Consts) -> ca.SX:
    """Inverse of eq (5): [T, M] -> the four motor thrusts (not saturated)."""
    arm = SQRT2_2 * c.l
    tq = total / 4
    mp = moments[0] / (4 * arm)
    mq = moments[1] / (4 * arm)
    mr = moments[2] / (4 * c.cD_cL)
    return ca.vertcat(tq - mp + mq + mr, tq + mp - mq + mr, tq + mp + mq - mr, tq - mp - mq - mr)


def virtual_inputs(total: ca.SX, moments: ca.SX, c: Consts) -> ca.SX:
    """Eq (6): adimensional [tau_T, tau_R, tau_P, tau_Y] of thrust and torques (paper's signs)."""
    four_tmax = 4 * c.Tmax
    k = 2 / (c.l * ca.sqrt(2))
    return ca.vertcat(
        1 + total / four_tmax,
        -moments[0] * k / four_tmax,
        -moments[1] * k / four_tmax,
        moments[2] / (c.cD_cL * four_tmax),
    )


#: Magnitude above which a value is treated as non-finite (also catches NaN: NaN < x is false).
FINITE_BOUND = 1e30


def is_finite(v: ca.SX) -> ca.SX:
    """1 where v is finite (and below FINITE_BOUND in magnitude), 0 for NaN and +-Inf."""
    return ca.fabs(v) < FINITE_BOUND


def _spread(values: list[ca.SX]) -> tuple[ca.SX, ca.SX]:
    """(min, max) of a list of scalars."""
    lo, hi = values[0], values[0]
    for v in values[1:]:
        lo, hi = ca.fmin(lo, v), ca.fmax(hi, v)
    return lo, hi


def desaturate(total: ca.SX, moments: ca.SX, c: Consts, raise_collective: ca.SX | float = 0.0) -> tuple[ca.SX, ca.SX]:
    """Motor thrusts for [T, M_B] inside [0, Tmax] with attitude priority (docs/controller.md, "Mixer").

    The inverse of eq (5) splits each motor's thrust into a collective share T/4, a roll/pitch
    differential d_rp,i and a yaw differential d_y,i.  When that is not realisable:

    1. roll and pitch come first: if the spread max d_rp - min d_rp exceeds Tmax, the roll/pitch
       torque is scaled down to fit;
    2. the yaw torque is scaled by the largest s in [0, 1] with spread(d_rp + s d_y) <= Tmax (with
       the scaled roll/pitch: yaw only where it fits, continuously in the command);
    3. the collective T/4, limited to [0, Tmax], gives way to the torques at the top (shifted down
       to Tmax - max d); at the bottom it is kept and the differentials are scaled down so that the
       lowest motor is at 0 (PX4's desaturation with airmode off: the thrust is never raised above
       its command, so a landing or grounded vehicle is not pushed up by its attitude loop).
       With ``raise_collective`` (1: the controller's recovery beyond the tilt envelope) the
       collective is instead raised to the least that realises the torques (PX4's airmode).

    Where the command is realisable nothing changes, so eq (5) holds exactly.  Returns the thrusts
    and 1.0 where any of the three steps changed the command.  A non-finite thrust or torque gives
    motors off (0) for that motor, as before."""
    arm = SQRT2_2 * c.l
    mp, mq, mr = moments[0] / (4 * arm), moments[1] / (4 * arm), moments[2] / (4 * c.cD_cL)
    d_rp = [-mp + mq, mp - mq, mp + mq, -mp - mq]
    d_y = [mr, mr, -mr, -mr]
    lo_rp, hi_rp = _spread(d_rp)
    spread_rp = hi_rp - lo_rp
    rp_scale = ca.if_else(spread_rp > c.Tmax, c.Tmax / ca.fmax(spread_rp, 1e-12), 1.0)
    d_rp = [rp_scale * v for v in d_rp]
    # Largest yaw share: every pair (i, j) with d_y,i > d_y,j bounds s by (Tmax - (a_i - a_j)) / (b_i - b_j).
    yaw_scale = ca.SX(1.0)
    for i in range(4):
        for j in range(4):
            db = d_y[i] - d_y[j]
            bound = (c.Tmax - (d_rp[i] - d_rp[j])) / ca.fmax(db, 1e-12)
            yaw_scale = ca.if_else(db > 1e-12, ca.fmin(yaw_scale, bound), yaw_scale)
    yaw_scale = ca.fmax(yaw_scale, 0.0)
    diff = [a + yaw_scale * b for a, b in zip(d_rp, d_y, strict=True)]
    lo, hi = _spread(diff)
    share = total / 4
    # The collective itself is feasible (0 <= T/4 <= Tmax); at the top it gives way to the torques
    # (shifted down), at the bottom it is kept and the torques are scaled down to fit (PX4's mixer
    # with airmode off: the thrust is never raised above the command, e.g. on the ground or landing).
    base = ca.fmin(ca.fmax(share, 0.0), c.Tmax)
    base = ca.if_else(raise_collective > 0.5, ca.fmax(base, -lo), base)
    collective = ca.fmin(base, c.Tmax - hi)
    low_scale = ca.if_else(collective + lo < 0.0, collective / ca.fmax(-lo, 1e-12), 1.0)
    diff = [low_scale * v for v in diff]
    changed = ca.logic_or(ca.logic_or(rp_scale != 1.0, yaw_scale != 1.0),
                          ca.logic_or(collective != share, low_scale != 1.0))
    thrusts, clipped = saturate_thrusts(ca.vertcat(*[collective + v for v in diff]), c)
    return thrusts, ca.fmax(ca.if_else(changed, 1.0, 0.0), clipped)


def saturate_thrusts(thrusts: ca.SX, c: Consts) -> tuple[ca.SX, ca.SX]:
    """Clip each motor thrust to [0, Tmax]; returns (clipped, 1.0 where any was clipped).

    A non-finite thrust maps to 0 (motor off is the safe value for a NaN command)."""
    finite = [is_finite(t) for t in ca.vertsplit(thrusts)]
    clipped = []
    flag = ca.SX(0)
    for t, ok in zip(ca.vertsplit(thrusts), finite, strict=True):
        sat = ca.if_else(ok, ca.fmin(ca.fmax(t, 0), c.Tmax), 0)
        flag = ca.logic_or(flag, ca.logic_not(ca.logic_and(ok, sat == t)))
        clipped.append(sat)
    return ca.vertcat(*clipped), flag


def pwm(thrusts: ca.SX, c: Consts) -> ca.SX:
    """PWM in microseconds, 1000..2000 (docs/spec.md section 1): linear, or sqrt when quadratic_pwm is set."""
    ratio = thrusts / c.Tmax
    shaped = ca.if_else(c.quadratic_pwm > 0.5, ca.sqrt(ca.fmax(ratio, 0)), ratio)
    return 1000 + 1000 * shaped


def plant_rhs(x: ca.SX, thrusts: ca.SX, d: ca.SX, c: Consts) -> ca.SX:
    """Continuous dynamics x_dot = f(x, T, d): eqs (1)-(2) in NED/FRD plus docs/spec.md section 7 effects.

    p_dd = g e3 - (T/m) R e3 + R a_drag,B + f_ext/m, with linear rotor drag on the airspeed
    (v - wind) in body axes; eta_dot = W^-1 omega; I omega_dot = -omega x (I omega) + M_B + M_gyro,
    with M_gyro = -omega x h_r the rotors' gyroscopic torque (h_r = J_r (-O1 - O2 + O3 + O4) e3,
    motors 1, 2 counter-clockwise seen from above, O_i = sqrt(T_i / b)).  Motor i gives (1 - loss_i) of
    the thrust T_i it is commanded (and its torque with it: the rotor turns slower).
    """
    vel, eta, omega = x[3:6], x[6:9], x[9:12]
    wind, drag_xy, drag_z, rotor_inertia, f_ext = d[0:3], d[3], d[4], d[5], d[6:9]
    thrusts = thrusts * (1 - d[9:13])
    u = allocation(thrusts, c)
    rot = rotation(eta)
    v_rel_body = ca.mtimes(rot.T, vel - wind)
    a_drag_body = -ca.vertcat(drag_xy * v_rel_body[0], drag_xy * v_rel_body[1], drag_z * v_rel_body[2])
    acc = c.g * E3 - (u[0] / c.m) * ca.mtimes(rot, E3) + ca.mtimes(rot, a_drag_body) + f_ext / c.m
    speeds = [ca.sqrt(ca.fmax(t, 0) / c.b + 1e-6) for t in ca.vertsplit(thrusts)]
    h_rotor = rotor_inertia * (-speeds[0] - speeds[1] + speeds[2] + speeds[3])
    inertia = c.inertia()
    torque = u[1:4] - ca.cross(omega, ca.mtimes(inertia, omega)) - ca.cross(omega, h_rotor * E3)
    omega_dot = ca.vertcat(torque[0] / c.Ixx, torque[1] / c.Iyy, torque[2] / c.Izz)
    return ca.vertcat(vel, acc, ca.mtimes(euler_rate_matrix_inv(eta), omega), omega_dot)


def ground_contact(x: ca.SX) -> ca.SX:
    """No penetration below z = 0 (NED, ground plane).

    On contact the vehicle rests on its legs: it stops, except for an upward velocity, and stays level
    (roll, pitch and body rates zeroed; yaw kept), so it can only leave the ground by lifting off."""
    on_ground = x[2] >= 0
    z = ca.fmin(x[2], 0)

    def rest(v: ca.SX) -> ca.SX:
        return ca.if_else(on_ground, 0, v)

    vz = ca.if_else(on_ground, ca.fmin(x[5], 0), x[5])
    return ca.vertcat(x[0], x[1], z, rest(x[3]), rest(x[4]), vz, rest(x[6]), rest(x[7]), x[8],
                      rest(x[9]), rest(x[10]), rest(x[11]))


def plant_step(x: ca.SX, thrusts: ca.SX, d: ca.SX, c: Consts, substeps: int) -> ca.SX:
    """Classical RK4 over one controller period dt (``substeps`` steps), thrusts and d held."""
    h = c.dt / substeps
    for _ in range(substeps):
        k1 = plant_rhs(x, thrusts, d, c)
        k2 = plant_rhs(x + h / 2 * k1, thrusts, d, c)
        k3 = plant_rhs(x + h / 2 * k2, thrusts, d, c)
        k4 = plant_rhs(x + h * k3, thrusts, d, c)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ground_contact(x)
