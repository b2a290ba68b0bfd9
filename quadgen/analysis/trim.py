"""Trim points of the discrete closed loop: hover, steady forward flight, steady coordinated turn.

The closed loop is the map of one controller period (dt = 1/rate_hz),

    s_{k+1} = F(s_k, r_k, k),   s = (x, ctrl_state[, motors]),   r (layout.REF),

made of the registry's ``closed_loop_step`` (controller_step: outer loop eqs 9-11, inner loop eq 13,
feedback linearisation eq 12, mixer eq 5, saturation; the first-order motor lag; plant_step: RK4 over
dt) with no measurement noise.  Without motor lag (tau = 0) the motors follow the command within the
period and s = (x, ctrl_state) has 16 entries; with a motor time constant tau > 0 the four motor
thrusts are states too (20 entries), stepped by the motor law ``motor_step`` (eq M3 of
quadgen/model/motor.py: the exact zero-order-hold discretisation of eq M1 at the controller rate,
with the factor ``lag`` of eq M2), the same one the simulator flies (docs/CONTRACTS.md).

Hover is an ordinary fixed point.  Forward flight and the turn are not: the vehicle moves.  They are
*relative equilibria*: the closed loop is equivariant under a rigid motion g of the horizontal plane,

    F(g s, g r) = g F(s, r),

(translations: the laws use p_r - p and velocities only; the filter of the outer loop's measured rate
error u = -k_P1,xy p - p_dot shifts by -k_P1,xy t; rotations about the vertical: the laws are
isotropic in x-y and eq (10) rotates V_xy into the heading, so a rotation by alpha with psi -> psi +
alpha leaves them unchanged; horizontal feed-forward vectors of the reference rotate; motor thrusts
are invariant).  A trim is (s*, r*) with

    F(s*, r*) = g s*          and the reference advanced along the trajectory, r_k = g^k r*,

so that s_k = g^k s* for all k: the vehicle flies the manoeuvre exactly.  In coordinates moving with
the vehicle, xi_k = g^-k s_k, the closed loop is time-invariant, xi_{k+1} = g^-1 F(xi_k, r* + dr_k),
and (s*, r*) is its fixed point.  Its linearisation is A = G^-1 dF/ds, B = G^-1 dF/dr with G the
linear part of g (identity for a translation).  This is "linearise the error dynamics with the
reference advanced along the trajectory".

- ``hover``: g = identity, vehicle at (0, 0, -h), psi = 0.
- ``forward``: g = translation by v dt along north per period, v = 2 pi R / circle_s (the circle's
  speed, 2.2-2.3 m/s with the default task).  With the nominal plant (no drag) no tilt is needed and
  the linearisation equals hover's (pass d with drag_xy > 0 for a tilted trim); the outer loop
  holds a steady position lead of the reference, which the trim solves for.
- ``banked``: the steady coordinated turn on the circle of radius R at speed v: g = rotation by
  Omega dt about the circle's centre (NED origin, vehicle at (0, -R, -h) flying north, the centre to
  its right), Omega = v / R, heading tangent to the circle (psi_r advancing at Omega), centripetal
  acceleration v^2 / R, bank angle phi = atan(v^2 / (R g)).  The task itself flies the circle at
  psi_r = 0; that orbit is periodic, not an equilibrium in any frame (its exact analysis would be
  Floquet's, over a lap), and its frozen-time linearisations differ from this one by where the bank
  sits between roll and pitch and by the yaw-rate terms, which the feedback linearisation cancels in
  the inner loop.  A coordinated turn is the steady manoeuvre a control engineer trims and certifies.

The reference's feed-forward entries (every entry of layout.REF besides x_r, y_r, z_r, psi_r) are
fixed, not solved for: zero by default (the paper's task flies without feed-forward), or with
``feedforward=True`` the derivatives of the position reference along the manoeuvre (forward: the
velocity v north; the turn: velocity Omega (-y_r, x_r) and acceleration -Omega^2 (x_r, y_r) of the
reference point circling the centre).  The trim pins the vehicle's position (x, y, z) and heading psi
and solves F(s, r) - g s = 0, s_pinned = pinned values, r_ff = its fixed value, for (s, r) by Newton's
method on CasADi jacobians, starting from the analytic solution of the continuous model.
Unreachable trims raise :class:`TrimError` (total thrust above 4 T_max, a motor above T_max or below
0, a bank at or beyond the controller's tilt limit, or no convergence).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from quadgen.model import layout
from quadgen.model.functions import build
from quadgen.model.motor import MOTOR_TAU_MAX_S, motor_lag_factor
from quadgen.model.params import Params

#: Names of the trim points, in report order.
TRIM_NAMES: tuple[str, ...] = ("hover", "forward", "banked")
#: Closed-loop state without motor lag: plant state then controller filter state.  The velocity
#: loop's integrators (layout.INTEGRATOR_STATE) are held at zero: the loop analysed is the one without
#: integral action, exact for the paper's controller (k_I = 0) and the proportional part of the
#: deployable one (its integrators act below k_I, docs/linear.md).
CL_STATE: tuple[str, ...] = layout.STATE + layout.FILTER_STATE
N_CL: int = len(CL_STATE)
#: The motor thrust states appended with a motor lag (N).
MOTOR_STATE: tuple[str, ...] = tuple(f"motor{i + 1}" for i in range(layout.N_MOTORS))
#: States the trim pins (position and heading); the reference is solved for instead.
PIN_INDEX: tuple[int, ...] = tuple(layout.STATE.index(n) for n in ("x", "y", "z", "psi"))
#: The reference's pose entries (solved for by the trim); every other entry is feed-forward (fixed).
POSE_REF: tuple[str, ...] = ("x_r", "y_r", "z_r", "psi_r")
POSE_INDEX: tuple[int, ...] = tuple(layout.REF.index(n) for n in POSE_REF)
FF_INDEX: tuple[int, ...] = tuple(i for i, n in enumerate(layout.REF) if n not in POSE_REF)
#: Largest motor time constant any analysis accepts (s): a vehicle's limit (quadgen.model.motor).
MOTOR_TAU_MAX = MOTOR_TAU_MAX_S

_KP1_XY = layout.GAINS.index("kP1_xy")
_IXR, _IYR, _IZR, _IPSIR = POSE_INDEX


def _horizontal_pairs(names: tuple[str, ...]) -> tuple[tuple[int, int], ...]:
    """Index pairs (i, j) of the north/east components of a horizontal vector in a layout: names that
    differ only in their first 'x' -> 'y' (x/y, vx/vy, zf_x/zf_y, x_r/y_r, vx_r/vy_r, ...)."""
    pairs = []
    for i, n in enumerate(names):
        if "x" in n:
            m = n.replace("x", "y", 1)
            if m != n and m in names:
                pairs.append((i, names.index(m)))
    return tuple(pairs)


#: Horizontal vectors of the closed-loop state and of the reference (rotated by g).
_S_PAIRS = _horizontal_pairs(CL_STATE)
_R_PAIRS = _horizontal_pairs(layout.REF)
_IX, _IY = layout.STATE.index("x"), layout.STATE.index("y")
_IPSI = layout.STATE.index("psi")
_IZX, _IZY = CL_STATE.index("zf_x"), CL_STATE.index("zf_y")


class TrimError(ValueError):
    """A trim point cannot be reached by this vehicle and controller (the message says why)."""


def closed_loop_states(motors: bool) -> tuple[str, ...]:
    """Names of the closed-loop state: layout.STATE + layout.CTRL_STATE (+ MOTOR_STATE with a motor lag)."""
    return CL_STATE + (MOTOR_STATE if motors else ())


def check_motor_tau(tau: float) -> float:
    """``tau`` as a float if it is a finite motor time constant in [0, MOTOR_TAU_MAX] s, else ValueError."""
    if isinstance(tau, bool) or not isinstance(tau, (int, float, np.floating, np.integer)):
        raise ValueError(f"the motor time constant must be a number of seconds, got {tau!r}")
    tau = float(tau)
    if not (math.isfinite(tau) and 0.0 <= tau <= MOTOR_TAU_MAX):
        raise ValueError(f"the motor time constant must be in [0, {MOTOR_TAU_MAX:g}] s, got {tau!r}")
    return tau


def lag_factor(params: Params, tau: float) -> float:
    """Per-period motor-lag factor of eq (M2) (1.0 for tau = 0), the simulator's own
    (:func:`quadgen.model.motor.motor_lag_factor`)."""
    return float(motor_lag_factor(params.controller.dt, check_motor_tau(tau)))


# --------------------------------------------------------------------------------------------------
# The rigid motion g of a relative equilibrium


def frame_action(s, r, translation, alpha, kp1_xy):
    """Apply g (rotation by ``alpha`` about the vertical through the origin, then ``translation``
    in the horizontal plane) to a closed-loop state s (16 or 20, or (16|20, N)) and a reference r
    (layout.REF, or (N_REF, N)).

    Works on CasADi symbols and on numpy arrays.  Positions rotate and translate; velocities, the
    outer-loop filter states and the reference's horizontal feed-forward rotate; the filter states
    also shift by -k_P1,xy t (they filter u = -k_P1,xy p - p_dot); psi and psi_r advance by alpha;
    everything else (heights, vertical components, motor thrusts, ...) is invariant.
    """
    symbolic = isinstance(s, (ca.SX, ca.MX))
    cos, sin = (ca.cos, ca.sin) if symbolic else (np.cos, np.sin)
    c, si = cos(alpha), sin(alpha)
    tx, ty = translation[0], translation[1]
    n_s, n_r = s.shape[0], r.shape[0]

    new_s: dict[int, object] = {}
    for i, j in _S_PAIRS:
        new_s[i], new_s[j] = c * s[i] - si * s[j], si * s[i] + c * s[j]
    new_s[_IX] = new_s[_IX] + tx
    new_s[_IY] = new_s[_IY] + ty
    new_s[_IZX] = new_s[_IZX] - kp1_xy * tx
    new_s[_IZY] = new_s[_IZY] - kp1_xy * ty
    new_s[_IPSI] = s[_IPSI] + alpha
    new_r: dict[int, object] = {}
    for i, j in _R_PAIRS:
        new_r[i], new_r[j] = c * r[i] - si * r[j], si * r[i] + c * r[j]
    new_r[_IXR] = new_r[_IXR] + tx
    new_r[_IYR] = new_r[_IYR] + ty
    new_r[_IPSIR] = r[_IPSIR] + alpha
    if symbolic:
        s_out = ca.vertcat(*[new_s.get(i, s[i]) for i in range(n_s)])
        r_out = ca.vertcat(*[new_r.get(i, r[i]) for i in range(n_r)])
    else:
        s_out = np.array([np.broadcast_to(new_s.get(i, s[i]), np.shape(s[i])) for i in range(n_s)], dtype=float)
        r_out = np.array([np.broadcast_to(new_r.get(i, r[i]), np.shape(r[i])) for i in range(n_r)], dtype=float)
    return s_out, r_out


def frame_linear_part(alpha: float, n_s: int = N_CL) -> np.ndarray:
    """G, the linear part of g on the closed-loop state (n_s x n_s): rotations of (x, y), (vx, vy),
    (zf_x, zf_y) by alpha, identity elsewhere."""
    g = np.eye(n_s)
    c, s = math.cos(alpha), math.sin(alpha)
    for i, j in _S_PAIRS:
        g[np.ix_([i, j], [i, j])] = [[c, -s], [s, c]]
    return g


def frame_linear_part_sx(alpha: ca.SX, n_s: int = N_CL) -> ca.SX:
    """Symbolic :func:`frame_linear_part`."""
    c, s = ca.cos(alpha), ca.sin(alpha)
    g = ca.SX.eye(n_s)
    for i, j in _S_PAIRS:
        g[i, i], g[i, j], g[j, i], g[j, j] = c, -s, s, c
    return g


# --------------------------------------------------------------------------------------------------
# The symbolic closed loop


@dataclass(frozen=True)
class ClosedLoopModel:
    """CasADi functions of the discrete closed loop for one parameter set and disturbance d.

    ``motors``: whether the motor thrusts are states (a motor lag, tau > 0); the lag factor of eq M2
    is an input of every function (ignored without motor states), so one model
    serves every tau.

    ``step(s, r, gains, lag) -> (s_next, T, aux)``: the registry's closed_loop_step without noise: the
    controller on the exact state, the motor lag, plant_step with the lagged thrusts held over dt; T
    is the motor thrust the plant receives (the command without lag).  ``trim_newton(w, gains, lag, t,
    alpha, pin, ff0, ff_mat) -> (res, jac)`` with w = (s, r): the residual [F(s, r) - g s; s_pinned -
    pin; r_ff - (ff_mat r + ff0)] (:meth:`TrimSpec.feedforward`) and its jacobian in w.
    """

    params: Params
    d: tuple[float, ...]
    motors: bool
    registry: dict[str, ca.Function] = field(repr=False, compare=False)
    step: ca.Function = field(repr=False, compare=False)
    trim_newton: ca.Function = field(repr=False, compare=False)

    @property
    def dt(self) -> float:
        """Controller period (s)."""
        return self.params.controller.dt

    @property
    def states(self) -> tuple[str, ...]:
        """Names of the closed-loop state."""
        return closed_loop_states(self.motors)

    @property
    def n_s(self) -> int:
        """Size of the closed-loop state (16, or 20 with motor states)."""
        return len(self.states)


def closed_loop_expr(reg: dict[str, ca.Function], s: ca.SX, r: ca.SX, gains: ca.SX, d: ca.DM, lag: ca.SX,
                     motors: bool, noise: ca.SX | None = None) -> dict[str, ca.SX]:
    """The registry's ``closed_loop_step`` on the closed-loop state s (x, ctrl[, motors]).

    Returns its outputs by name plus ``s_next``.  Without motor states the motors enter as zeros with
    lag 1, so that motors_next = T_cmd (no lag)."""
    x = s[: layout.N_STATE]
    ctrl = ca.vertcat(s[layout.N_STATE: N_CL], ca.DM.zeros(len(layout.INTEGRATOR_STATE)))
    m = s[N_CL:] if motors else ca.DM.zeros(layout.N_MOTORS)
    out = reg["closed_loop_step"].call({
        "x": x, "motors": m, "ctrl_state": ctrl, "ref": r, "gains": gains, "d": d,
        "noise": ca.DM.zeros(layout.N_STATE) if noise is None else noise, "lag": lag if motors else 1.0,
    })
    parts = [out["x_next"], out["ctrl_state_next"][: len(layout.FILTER_STATE)]] + (
        [out["motors_next"]] if motors else [])
    out = dict(out)
    out["s_next"] = ca.vertcat(*parts)
    return out


def closed_loop_model(params: Params, d: np.ndarray | None = None, motors: bool = False) -> ClosedLoopModel:
    """Build (and cache) the closed-loop CasADi functions for ``params``, disturbance ``d`` and with or
    without motor states."""
    dv = tuple(np.zeros(layout.N_DIST) if d is None else np.asarray(d, dtype=float).reshape(-1))
    if len(dv) != layout.N_DIST:
        raise ValueError(f"d must have {layout.N_DIST} entries ({', '.join(layout.DIST)})")
    return _closed_loop_model_cached(params, dv, bool(motors))


@lru_cache(maxsize=8)
def _closed_loop_model_cached(params: Params, d: tuple[float, ...], motors: bool) -> ClosedLoopModel:
    reg = build(params)
    n_s = len(closed_loop_states(motors))
    s, r = ca.SX.sym("s", n_s), ca.SX.sym("r", layout.N_REF)
    gains, lag = ca.SX.sym("gains", layout.N_GAINS), ca.SX.sym("lag")
    out = closed_loop_expr(reg, s, r, gains, ca.DM(list(d)), lag, motors)
    s_next = out["s_next"]
    step = ca.Function("cl_step", [s, r, gains, lag], [s_next, out["motors_next"], out["aux"]],
                       ["s", "r", "gains", "lag"], ["s_next", "T", "aux"])
    t, alpha = ca.SX.sym("t", 2), ca.SX.sym("alpha")
    pin = ca.SX.sym("pin", len(PIN_INDEX))
    ff0, ff_mat = ca.SX.sym("ff0", len(FF_INDEX)), ca.SX.sym("ff_mat", len(FF_INDEX), layout.N_REF)
    gs, _ = frame_action(s, r, t, alpha, gains[_KP1_XY])
    res = ca.vertcat(s_next - gs, ca.vertcat(*[s[i] for i in PIN_INDEX]) - pin,
                     ca.vertcat(*[r[i] for i in FF_INDEX]) - ca.mtimes(ff_mat, r) - ff0)
    w = ca.vertcat(s, r)
    trim_newton = ca.Function(
        "trim_newton", [w, gains, lag, t, alpha, pin, ff0, ff_mat], [res, ca.jacobian(res, w)],
        ["w", "gains", "lag", "t", "alpha", "pin", "ff0", "ff_mat"], ["res", "jac"],
    )
    return ClosedLoopModel(params=params, d=d, motors=motors, registry=reg, step=step, trim_newton=trim_newton)


# --------------------------------------------------------------------------------------------------
# Trim points


@dataclass(frozen=True)
class TrimSpec:
    """What a trim point asks for: pinned position/heading, the per-period rigid motion g and how the
    reference's feed-forward is fixed."""

    name: str
    speed: float            # m/s along the path
    turn_rate: float        # Omega (rad/s), psi_r advances at this rate
    radius: float           # m (0 for hover/forward)
    translation: tuple[float, float]  # g's translation per controller period (m, NED x-y)
    rotation: float         # g's rotation per controller period (rad)
    pin: tuple[float, float, float, float]  # x, y, z, psi of the vehicle at the trim
    bank: float = 0.0       # atan(v^2 / (R g)) (rad) of the continuous model: what the trim should show
    dt: float = 0.0025      # controller period (s)
    feedforward: bool = False  # the reference carries the manoeuvre's velocity / acceleration

    @property
    def centripetal(self) -> float:
        """Centripetal acceleration Omega^2 R = v^2 / R (m/s^2)."""
        return self.turn_rate**2 * self.radius

    def ff_affine(self) -> tuple[np.ndarray, np.ndarray]:
        """(ff0, F): the trim fixes the feed-forward entries of the reference (FF_INDEX) at F r + ff0.

        Without ``feedforward`` they are zero.  With it, each horizontal velocity pair of layout.REF is
        the reference point's velocity under g, translation / dt + Omega (-y_r, x_r), and each
        acceleration pair its acceleration -Omega^2 (x_r, y_r) (names starting with 'v' and 'a');
        vertical components are zero (level flight)."""
        n_ff = len(FF_INDEX)
        ff0, mat = np.zeros(n_ff), np.zeros((n_ff, layout.N_REF))
        if not self.feedforward:
            return ff0, mat
        row = {i: k for k, i in enumerate(FF_INDEX)}
        om = self.turn_rate
        for i, j in _R_PAIRS:
            if i not in row or j not in row:
                continue
            kind = layout.REF[i][0]
            if kind == "v":
                ff0[row[i]], ff0[row[j]] = self.translation[0] / self.dt, self.translation[1] / self.dt
                mat[row[i], _IYR], mat[row[j], _IXR] = -om, om
            elif kind == "a":
                mat[row[i], _IXR], mat[row[j], _IYR] = -om * om, -om * om
        return ff0, mat


@dataclass(frozen=True)
class TrimPoint:
    """A relative equilibrium of the discrete closed loop: F(s*, r*) = g s*, r_k = g^k r*."""

    name: str
    x: np.ndarray         # plant state (12), layout.STATE
    ctrl: np.ndarray      # controller filter state (4), layout.CTRL_STATE
    ref: np.ndarray       # reference r* at this step, layout.REF
    thrusts: np.ndarray   # motor thrusts T* (4) the plant receives, N
    gains: np.ndarray     # gain vector (10) the trim holds for
    d: np.ndarray         # plant disturbance input (9)
    spec: TrimSpec
    dt: float
    residual: float       # max |F(s*, r*) - g s*|
    aux: np.ndarray = field(repr=False)
    motor_tau_s: float = 0.0                     # motor time constant (s); 0 = no lag
    motors: np.ndarray = field(default_factory=lambda: np.zeros(0))  # motor states (4 with a lag, else none)

    @property
    def lag(self) -> float:
        """Per-period motor-lag factor of eq (M2) (1 without lag)."""
        return float(motor_lag_factor(self.dt, self.motor_tau_s))

    @property
    def has_motors(self) -> bool:
        """Whether the motor thrusts are closed-loop states (tau > 0)."""
        return self.motors.size > 0

    @property
    def states(self) -> tuple[str, ...]:
        """Names of the closed-loop state."""
        return closed_loop_states(self.has_motors)

    @property
    def s(self) -> np.ndarray:
        """Closed-loop state: x, ctrl (and the motor thrusts with a lag)."""
        return np.concatenate([self.x, self.ctrl, self.motors])

    @property
    def rotation(self) -> float:
        """g's rotation per controller period (rad)."""
        return self.spec.rotation

    @property
    def translation(self) -> tuple[float, float]:
        """g's translation per controller period (m)."""
        return self.spec.translation

    def advance(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(s_k, r_k) = (g^k s*, g^k r*): where the vehicle and its reference are k periods later."""
        s, r = self.s, self.ref
        kp1 = self.gains[_KP1_XY]
        for _ in range(k):
            s, r = frame_action(s, r, self.translation, self.rotation, kp1)
        return s, r

    def summary(self) -> dict[str, float | str | bool | list[float]]:
        """Plain-number description of the trim (for text and JSON output)."""
        a = dict(zip(layout.AUX, self.aux.tolist(), strict=True))
        return {
            "name": self.name,
            "speed_m_s": self.spec.speed,
            "turn_rate_rad_s": self.spec.turn_rate,
            "radius_m": self.spec.radius,
            "bank_deg": math.degrees(self.x[6]),
            "pitch_deg": math.degrees(self.x[7]),
            "x": self.x.tolist(),
            "ctrl_state": self.ctrl.tolist(),
            "ref": self.ref.tolist(),
            "ref_names": list(layout.REF),
            "feedforward": self.spec.feedforward,
            "thrusts_N": self.thrusts.tolist(),
            "T_total_N": float(np.sum(self.thrusts)),
            "motor_tau_s": self.motor_tau_s,
            "e_psi_rad": a["e_psi"],
            "residual": self.residual,
        }


def trim_spec(name: str, params: Params, feedforward: bool = False) -> TrimSpec:
    """The requested flight condition of trim point ``name`` (before solving), with reachability checks."""
    if name not in TRIM_NAMES:
        raise TrimError(f"unknown trim point {name!r}: choose one of {', '.join(TRIM_NAMES)}")
    tr, v, dt = params.trajectory, params.vehicle, params.controller.dt
    h = tr.altitude_m
    radius = tr.radius_m
    omega = 2 * math.pi / tr.circle_s
    speed = omega * radius
    ff = bool(feedforward)
    if name == "hover":
        return TrimSpec(name, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0, (0.0, 0.0, -h, 0.0), dt=dt, feedforward=ff)
    if name == "forward":
        return TrimSpec(name, speed, 0.0, 0.0, (speed * dt, 0.0), 0.0, (0.0, 0.0, -h, 0.0), dt=dt, feedforward=ff)
    accel = omega**2 * radius
    total = v.m * math.hypot(v.g, accel)
    if total >= 4 * v.Tmax:
        raise TrimError(
            f"banked: the steady turn at v = {speed:.3g} m/s on R = {radius:.3g} m (centripetal "
            f"{accel:.3g} m/s^2) needs a total thrust m sqrt(g^2 + (v^2/R)^2) = {total:.4g} N, more than "
            f"4*Tmax = {4 * v.Tmax:.4g} N"
        )
    bank = math.atan2(accel, v.g)
    tilt_max = math.radians(params.controller.tilt_max_deg)
    if bank >= tilt_max:
        raise TrimError(
            f"banked: the steady turn at v = {speed:.3g} m/s on R = {radius:.3g} m needs a bank of "
            f"atan(v^2/(R g)) = {math.degrees(bank):.3g} deg, at or beyond the controller's tilt limit "
            f"controller.tilt_max_deg = {params.controller.tilt_max_deg:g} deg"
        )
    return TrimSpec(name, speed, omega, radius, (0.0, 0.0), omega * dt, (0.0, -radius, -h, 0.0), bank, dt=dt,
                    feedforward=ff)


def _initial_guess(spec: TrimSpec, params: Params, gains: np.ndarray, motors: bool) -> np.ndarray:
    """Analytic trim of the continuous model (eta_dd = v exactly, filters at steady state)."""
    v, n_f = params.vehicle, params.controller.derivative_filter_N
    kp1xy, kp2xy, kdxy = gains[2], gains[3], gains[4]
    kp1psi = gains[6]
    s = np.zeros(len(closed_loop_states(motors)))
    r = np.zeros(layout.N_REF)
    s[list(PIN_INDEX)] = spec.pin
    r[_IZR] = spec.pin[2]
    om, rad = spec.turn_rate, spec.radius
    speed = spec.speed
    # velocity north; the outer loop's filter sees the ramp u = -kP1 p - v, derivative -kP1 v
    s[layout.STATE.index("vx")] = speed
    s[_IZX] = -speed + kp1xy * speed / n_f
    # steady x law: k_P2 (k_P1 e_x + v_ff - v) = k_D k_P1 v (the filtered derivative of the ramp)
    v_ff = speed if spec.feedforward else 0.0
    e_x = (kdxy * kp1xy * speed / kp2xy + speed - v_ff) / kp1xy
    r[_IXR] = s[_IX] + e_x
    r[_IYR] = s[_IY]
    accel = om**2 * rad
    if spec.name == "banked":
        phi = math.atan2(accel, v.g)
        s[layout.STATE.index("phi")] = phi
        s[[layout.STATE.index(n) for n in ("p", "q", "r")]] = [0.0, math.sin(phi) * om, math.cos(phi) * om]
        vy_cmd = math.hypot(v.g, accel) * phi          # phi_r = (m / T) V_y at psi = 0
        a_ff = accel if spec.feedforward else 0.0          # the centripetal feed-forward, towards the centre
        r[_IYR] = s[_IY] + (vy_cmd - a_ff) / (kp1xy * kp2xy)
        s[_IZY] = -kp1xy * s[_IY]
        r[_IPSIR] = om / kp1psi
    if motors:
        s[N_CL:] = v.m * math.hypot(v.g, accel) / layout.N_MOTORS
    ff0, mat = spec.ff_affine()
    r[list(FF_INDEX)] = mat @ r + ff0
    return np.concatenate([s, r])


def _newton(model: ClosedLoopModel, w0: np.ndarray, gains: np.ndarray, lag: float, spec: TrimSpec,
            tol: float = 1e-12, max_iter: int = 30) -> tuple[np.ndarray, float]:
    """Newton's method on the stacked trim residual; returns (w, max |residual|)."""
    w = w0.copy()
    res_norm = math.inf
    ff0, mat = spec.ff_affine()
    for _ in range(max_iter):
        res, jac = model.trim_newton(w, gains, lag, spec.translation, spec.rotation, spec.pin, ff0, mat)
        res = np.asarray(res).ravel()
        res_norm = float(np.max(np.abs(res)))
        if not np.isfinite(res_norm):
            break
        if res_norm < tol:
            break
        try:
            w = w - np.linalg.solve(np.asarray(jac), res)
        except np.linalg.LinAlgError:
            res_norm = math.inf
            break
    return w, res_norm


def trim_residual(s: np.ndarray, r: np.ndarray, s_next: np.ndarray, gains: np.ndarray, spec: TrimSpec) -> np.ndarray:
    """Trim residual [F(s, r) - g s; s_pinned - pin; r_ff - (F r + ff0)] for a batch: s, s_next (N, n_s),
    r (N, N_REF), gains (N, 10) -> (N, n_s + N_REF)."""
    gs, _ = frame_action(s.T, r.T, spec.translation, spec.rotation, gains[:, _KP1_XY])
    ff0, mat = spec.ff_affine()
    return np.hstack([s_next - gs.T, s[:, list(PIN_INDEX)] - np.asarray(spec.pin),
                      r[:, list(FF_INDEX)] - r @ mat.T - ff0])


def trim_jacobian(a_mat: np.ndarray, b_mat: np.ndarray, spec: TrimSpec) -> np.ndarray:
    """Jacobian (N, n_w, n_w), n_w = n_s + N_REF, of :func:`trim_residual` in w = (s, r) from the
    moving-frame A = G^-1 dF/ds, B = G^-1 dF/dr (N, n_s, n_s) and (N, n_s, N_REF):
    [[G (A - I), G B], [P, 0], [0, E_ff - F]]."""
    n, n_s = a_mat.shape[0], a_mat.shape[1]
    g = frame_linear_part(spec.rotation, n_s)
    n_w = n_s + layout.N_REF
    jac = np.zeros((n, n_w, n_w))
    jac[:, :n_s, :n_s] = g @ (a_mat - np.eye(n_s))
    jac[:, :n_s, n_s:] = g @ b_mat
    for row, col in enumerate(PIN_INDEX):
        jac[:, n_s + row, col] = 1.0
    _, mat = spec.ff_affine()
    base = n_s + len(PIN_INDEX)
    for row, i in enumerate(FF_INDEX):
        jac[:, base + row, n_s:] = -mat[row]
        jac[:, base + row, n_s + i] += 1.0
    return jac


def trim_point(name: str, params: Params, gains: np.ndarray | None = None, d: np.ndarray | None = None,
               motor_tau_s: float = 0.0, feedforward: bool = False) -> TrimPoint:
    """Solve trim point ``name`` (hover | forward | banked) for ``gains`` (default: the manual gains),
    with a motor time constant ``motor_tau_s`` (s; 0 = no lag) and the reference's feed-forward zero or
    (``feedforward``) the manoeuvre's.

    Raises :class:`TrimError` when the manoeuvre is out of reach (see module docstring), ValueError for
    bad gains or a bad motor time constant."""
    tau = check_motor_tau(motor_tau_s)
    spec = trim_spec(name, params, feedforward)
    gains = params.gains.to_vector() if gains is None else np.asarray(gains, dtype=float).reshape(-1)
    if gains.shape != (layout.N_GAINS,) or not np.all(np.isfinite(gains)):
        raise ValueError(f"gains must be {layout.N_GAINS} finite numbers ({', '.join(layout.GAINS)})")
    motors = tau > 0.0
    lag = lag_factor(params, tau)
    model = closed_loop_model(params, d, motors)
    dvec = np.asarray(model.d)
    if spec.rotation != 0.0 and (np.any(dvec[[0, 1]] != 0) or np.any(dvec[[6, 7]] != 0)):
        raise TrimError("banked: a horizontal wind or external force breaks the turn's rotational symmetry")
    w, res = _newton(model, _initial_guess(spec, params, gains, motors), gains, lag, spec)
    if not res < 1e-9:
        raise TrimError(f"{name}: the trim did not converge (residual {res:.3g}); the manoeuvre is out of reach")
    n_s = model.n_s
    s, r = w[:n_s], w[n_s:]
    _, thrusts, aux = model.step(s, r, gains, lag)
    thrusts, aux = np.asarray(thrusts).ravel(), np.asarray(aux).ravel()
    a = dict(zip(layout.AUX, aux, strict=True))
    vmax = params.vehicle.Tmax
    if a["saturated"] > 0 or np.any(thrusts >= vmax) or np.any(thrusts <= 0):
        raise TrimError(
            f"{name}: the trim needs motor thrusts {np.round(thrusts, 4).tolist()} N outside (0, Tmax = {vmax} N)"
        )
    tilt_max = math.radians(params.controller.tilt_max_deg)
    if max(abs(a["phi_r"]), abs(a["theta_r"])) >= tilt_max * (1 - 1e-9):
        raise TrimError(
            f"{name}: the trim's attitude reference (phi_r, theta_r) = ({math.degrees(a['phi_r']):.3g}, "
            f"{math.degrees(a['theta_r']):.3g}) deg reaches the tilt limit {params.controller.tilt_max_deg:g} deg"
        )
    return TrimPoint(
        name=name, x=s[: layout.N_STATE].copy(), ctrl=s[layout.N_STATE: N_CL].copy(), ref=r.copy(),
        thrusts=thrusts, gains=gains.copy(), d=dvec.copy(), spec=spec, dt=params.controller.dt,
        residual=res, aux=aux, motor_tau_s=tau, motors=s[N_CL:].copy(),
    )


def all_trims(params: Params, gains: np.ndarray | None = None, motor_tau_s: float = 0.0,
              feedforward: bool = False) -> dict[str, TrimPoint]:
    """The three trim points (hover, forward, banked) for ``gains``."""
    return {name: trim_point(name, params, gains, motor_tau_s=motor_tau_s, feedforward=feedforward)
            for name in TRIM_NAMES}
