"""Trim points of the discrete closed loop: hover, steady forward flight, steady coordinated turn.

The closed loop is the map of one controller period (dt = 1/rate_hz),

    s_{k+1} = F(s_k, r_k, k),   s = (x, ctrl_state) in R^16,   r = (x_r, y_r, z_r, psi_r),

made of ``controller_step`` (outer loop eqs 9-11, inner loop eq 13, feedback linearisation eq 12,
mixer eq 5, saturation) and ``plant_step`` (RK4 over dt, thrusts held).  Hover is an ordinary fixed
point.  Forward flight and the turn are not: the vehicle moves.  They are *relative equilibria*:
the closed loop is equivariant under a rigid motion g of the horizontal plane,

    F(g s, g r) = g F(s, r),

(translations: the laws use p_r - p and velocities only; the filter of the outer loop's measured rate
error u = -k_P1,xy p - p_dot shifts by -k_P1,xy t; rotations about the vertical: the laws are
isotropic in x-y and eq (10) rotates V_xy into the heading, so a rotation by alpha with psi -> psi +
alpha leaves them unchanged).  A trim is (s*, r*) with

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

The trim pins the vehicle's position (x, y, z) and heading psi and solves the 16 + 4 equations
F(s, r) - g s = 0, s_pinned = pinned values, for the 20 unknowns (s, r) by Newton's method on CasADi
jacobians, starting from the analytic solution of the continuous model.  Unreachable trims raise
:class:`TrimError` (total thrust above 4 T_max, a motor above T_max or below 0, a bank at or beyond
the controller's tilt limit, or no convergence).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from quadgen.model import layout
from quadgen.model.functions import build
from quadgen.model.params import Params

#: Names of the trim points, in report order.
TRIM_NAMES: tuple[str, ...] = ("hover", "forward", "banked")
#: Closed-loop state: plant state then controller (filter) state.
CL_STATE: tuple[str, ...] = layout.STATE + layout.CTRL_STATE
N_CL: int = len(CL_STATE)
#: States the trim pins (position and heading); the reference is solved for instead.
PIN_INDEX: tuple[int, ...] = (0, 1, 2, 8)

_IX, _IY, _IVX, _IVY, _IPSI = 0, 1, 3, 4, 8
_IZX, _IZY = 12, 13
_KP1_XY = layout.GAINS.index("kP1_xy")


class TrimError(ValueError):
    """A trim point cannot be reached by this vehicle and controller (the message says why)."""


# --------------------------------------------------------------------------------------------------
# The rigid motion g of a relative equilibrium


def frame_action(s, r, translation, alpha, kp1_xy):
    """Apply g (rotation by ``alpha`` about the vertical through the origin, then ``translation``
    in the horizontal plane) to a closed-loop state s (16) and a reference r (4).

    Works on CasADi symbols and on numpy arrays.  Positions rotate and translate; velocities and the
    outer-loop filter states rotate; the filter states also shift by -k_P1,xy t (they filter
    u = -k_P1,xy p - p_dot); psi and psi_r advance by alpha; everything else is invariant.
    """
    symbolic = isinstance(s, (ca.SX, ca.MX))
    cos, sin = (ca.cos, ca.sin) if symbolic else (np.cos, np.sin)
    c, si = cos(alpha), sin(alpha)
    tx, ty = translation[0], translation[1]

    def rot(a, b):
        return c * a - si * b, si * a + c * b

    px, py = rot(s[_IX], s[_IY])
    vx, vy = rot(s[_IVX], s[_IVY])
    zx, zy = rot(s[_IZX], s[_IZY])
    rx, ry = rot(r[0], r[1])
    new_s = {
        _IX: px + tx, _IY: py + ty, _IVX: vx, _IVY: vy, _IPSI: s[_IPSI] + alpha,
        _IZX: zx - kp1_xy * tx, _IZY: zy - kp1_xy * ty,
    }
    if symbolic:
        s_out = ca.vertcat(*[new_s.get(i, s[i]) for i in range(N_CL)])
        r_out = ca.vertcat(rx + tx, ry + ty, r[2], r[3] + alpha)
    else:
        s_out = np.array([new_s.get(i, s[i]) for i in range(N_CL)], dtype=float)
        r_out = np.array([rx + tx, ry + ty, r[2], r[3] + alpha], dtype=float)
    return s_out, r_out


def frame_linear_part(alpha: float) -> np.ndarray:
    """G, the linear part of g on the closed-loop state (16 x 16): rotations of (x, y), (vx, vy),
    (zf_x, zf_y) by alpha, identity elsewhere."""
    g = np.eye(N_CL)
    c, s = math.cos(alpha), math.sin(alpha)
    for i, j in ((_IX, _IY), (_IVX, _IVY), (_IZX, _IZY)):
        g[np.ix_([i, j], [i, j])] = [[c, -s], [s, c]]
    return g


def frame_linear_part_sx(alpha: ca.SX) -> ca.SX:
    """Symbolic :func:`frame_linear_part`."""
    c, s = ca.cos(alpha), ca.sin(alpha)
    g = ca.SX.eye(N_CL)
    for i, j in ((_IX, _IY), (_IVX, _IVY), (_IZX, _IZY)):
        g[i, i], g[i, j], g[j, i], g[j, j] = c, -s, s, c
    return g


# --------------------------------------------------------------------------------------------------
# The symbolic closed loop


@dataclass(frozen=True)
class ClosedLoopModel:
    """CasADi functions of the discrete closed loop for one parameter set and disturbance d.

    ``step(s, r, gains) -> (s_next, T, aux)``: controller_step on the exact state, then plant_step with
    the (saturated) motor thrusts held over dt.  ``trim_newton(w, gains, t, alpha, pin) -> (res, jac)``
    with w = (s, r): the residual [F(s, r) - g s; s_pinned - pin] and its jacobian in w.
    """

    params: Params
    d: tuple[float, ...]
    registry: dict[str, ca.Function] = field(repr=False, compare=False)
    step: ca.Function = field(repr=False, compare=False)
    trim_newton: ca.Function = field(repr=False, compare=False)

    @property
    def dt(self) -> float:
        """Controller period (s)."""
        return self.params.controller.dt


def _closed_loop_expr(reg: dict[str, ca.Function], s: ca.SX, r: ca.SX, gains: ca.SX, d: ca.DM):
    x, ctrl = s[: layout.N_STATE], s[layout.N_STATE:]
    ctrl_next, thrusts, aux = reg["controller_step"](ctrl, x, r, gains)
    x_next = reg["plant_step"](x, thrusts, d)
    return ca.vertcat(x_next, ctrl_next), thrusts, aux


def closed_loop_model(params: Params, d: np.ndarray | None = None) -> ClosedLoopModel:
    """Build (and cache) the closed-loop CasADi functions for ``params`` and disturbance ``d``."""
    dv = tuple(np.zeros(layout.N_DIST) if d is None else np.asarray(d, dtype=float).reshape(-1))
    if len(dv) != layout.N_DIST:
        raise ValueError(f"d must have {layout.N_DIST} entries ({', '.join(layout.DIST)})")
    return _closed_loop_model_cached(params, dv)


@lru_cache(maxsize=8)
def _closed_loop_model_cached(params: Params, d: tuple[float, ...]) -> ClosedLoopModel:
    reg = build(params)
    s, r, gains = ca.SX.sym("s", N_CL), ca.SX.sym("r", layout.N_REF), ca.SX.sym("gains", layout.N_GAINS)
    dm = ca.DM(list(d))
    s_next, thrusts, aux = _closed_loop_expr(reg, s, r, gains, dm)
    step = ca.Function("cl_step", [s, r, gains], [s_next, thrusts, aux], ["s", "r", "gains"],
                       ["s_next", "T", "aux"])
    t, alpha, pin = ca.SX.sym("t", 2), ca.SX.sym("alpha"), ca.SX.sym("pin", len(PIN_INDEX))
    gs, _ = frame_action(s, r, t, alpha, gains[_KP1_XY])
    res = ca.vertcat(s_next - gs, ca.vertcat(*[s[i] for i in PIN_INDEX]) - pin)
    w = ca.vertcat(s, r)
    trim_newton = ca.Function(
        "trim_newton", [w, gains, t, alpha, pin], [res, ca.jacobian(res, w)],
        ["w", "gains", "t", "alpha", "pin"], ["res", "jac"],
    )
    return ClosedLoopModel(params=params, d=d, registry=reg, step=step, trim_newton=trim_newton)


# --------------------------------------------------------------------------------------------------
# Trim points


@dataclass(frozen=True)
class TrimSpec:
    """What a trim point asks for: pinned position/heading and the per-period rigid motion g."""

    name: str
    speed: float            # m/s along the path
    turn_rate: float        # Omega (rad/s), psi_r advances at this rate
    radius: float           # m (0 for hover/forward)
    translation: tuple[float, float]  # g's translation per controller period (m, NED x-y)
    rotation: float         # g's rotation per controller period (rad)
    pin: tuple[float, float, float, float]  # x, y, z, psi of the vehicle at the trim
    bank: float = 0.0       # atan(v^2 / (R g)) (rad) of the continuous model: what the trim should show

    @property
    def centripetal(self) -> float:
        """Centripetal acceleration Omega^2 R = v^2 / R (m/s^2)."""
        return self.turn_rate**2 * self.radius


@dataclass(frozen=True)
class TrimPoint:
    """A relative equilibrium of the discrete closed loop: F(s*, r*) = g s*, r_k = g^k r*."""

    name: str
    x: np.ndarray         # plant state (12), layout.STATE
    ctrl: np.ndarray      # controller filter state (4), layout.CTRL_STATE
    ref: np.ndarray       # reference r* (4) at this step, layout.REF
    thrusts: np.ndarray   # motor thrusts T* (4), N
    gains: np.ndarray     # gain vector (10) the trim holds for
    d: np.ndarray         # plant disturbance input (9)
    spec: TrimSpec
    dt: float
    residual: float       # max |F(s*, r*) - g s*|
    aux: np.ndarray = field(repr=False)

    @property
    def s(self) -> np.ndarray:
        """Closed-loop state (16): x then ctrl."""
        return np.concatenate([self.x, self.ctrl])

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

    def summary(self) -> dict[str, float | str | list[float]]:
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
            "thrusts_N": self.thrusts.tolist(),
            "T_total_N": float(np.sum(self.thrusts)),
            "e_psi_rad": a["e_psi"],
            "residual": self.residual,
        }


def trim_spec(name: str, params: Params) -> TrimSpec:
    """The requested flight condition of trim point ``name`` (before solving), with reachability checks."""
    if name not in TRIM_NAMES:
        raise TrimError(f"unknown trim point {name!r}: choose one of {', '.join(TRIM_NAMES)}")
    tr, v, dt = params.trajectory, params.vehicle, params.controller.dt
    h = tr.altitude_m
    radius = tr.radius_m
    omega = 2 * math.pi / tr.circle_s
    speed = omega * radius
    if name == "hover":
        return TrimSpec(name, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0, (0.0, 0.0, -h, 0.0))
    if name == "forward":
        return TrimSpec(name, speed, 0.0, 0.0, (speed * dt, 0.0), 0.0, (0.0, 0.0, -h, 0.0))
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
    return TrimSpec(name, speed, omega, radius, (0.0, 0.0), omega * dt, (0.0, -radius, -h, 0.0), bank)


def _initial_guess(spec: TrimSpec, params: Params, gains: np.ndarray) -> np.ndarray:
    """Analytic trim of the continuous model (eta_dd = v exactly, filters at steady state)."""
    v, n_f = params.vehicle, params.controller.derivative_filter_N
    kp1xy, kp2xy, kdxy = gains[2], gains[3], gains[4]
    kp1psi = gains[6]
    s = np.zeros(N_CL)
    r = np.zeros(layout.N_REF)
    s[[0, 1, 2, 8]] = spec.pin
    r[2] = spec.pin[2]
    om, rad = spec.turn_rate, spec.radius
    speed = spec.speed
    # velocity north; the outer loop's filter sees the ramp u = -kP1 p - v, derivative -kP1 v
    s[_IVX] = speed
    s[_IZX] = -speed + kp1xy * speed / n_f
    e_x = speed * (kp2xy + kdxy * kp1xy) / (kp1xy * kp2xy)
    r[0] = s[_IX] + e_x
    r[1] = s[_IY]
    if spec.name == "banked":
        accel = om**2 * rad
        phi = math.atan2(accel, v.g)
        s[6] = phi
        s[9:12] = [0.0, math.sin(phi) * om, math.cos(phi) * om]
        vy_cmd = math.hypot(v.g, accel) * phi          # phi_r = (m / T) V_y at psi = 0
        r[1] = s[_IY] + vy_cmd / (kp1xy * kp2xy)
        s[_IZY] = -kp1xy * s[_IY]
        r[3] = om / kp1psi
    return np.concatenate([s, r])


def _newton(model: ClosedLoopModel, w0: np.ndarray, gains: np.ndarray, spec: TrimSpec,
            tol: float = 1e-12, max_iter: int = 30) -> tuple[np.ndarray, float]:
    """Newton's method on the stacked trim residual; returns (w, max |residual|)."""
    w = w0.copy()
    res_norm = math.inf
    for _ in range(max_iter):
        res, jac = model.trim_newton(w, gains, spec.translation, spec.rotation, spec.pin)
        res = np.asarray(res).ravel()
        res_norm = float(np.max(np.abs(res)))
        if not np.isfinite(res_norm):
            break
        if res_norm < tol:
            break
        w = w - np.linalg.solve(np.asarray(jac), res)
    return w, res_norm


def trim_residual(s: np.ndarray, r: np.ndarray, s_next: np.ndarray, gains: np.ndarray, spec: TrimSpec) -> np.ndarray:
    """Trim residual [F(s, r) - g s; s_pinned - pin] for a batch: s, s_next (N, 16), r (N, 4),
    gains (N, 10) -> (N, 20)."""
    gs, _ = frame_action(s.T, r.T, spec.translation, spec.rotation, gains[:, _KP1_XY])
    return np.hstack([s_next - gs.T, s[:, list(PIN_INDEX)] - np.asarray(spec.pin)])


def trim_jacobian(a_mat: np.ndarray, b_mat: np.ndarray, spec: TrimSpec) -> np.ndarray:
    """Jacobian (N, 20, 20) of :func:`trim_residual` in w = (s, r) from the moving-frame A = G^-1 dF/ds,
    B = G^-1 dF/dr (N, 16, 16) and (N, 16, 4): [[G (A - I), G B], [P, 0]]."""
    g = frame_linear_part(spec.rotation)
    n = a_mat.shape[0]
    jac = np.zeros((n, N_CL + layout.N_REF, N_CL + layout.N_REF))
    jac[:, :N_CL, :N_CL] = g @ (a_mat - np.eye(N_CL))
    jac[:, :N_CL, N_CL:] = g @ b_mat
    for row, col in enumerate(PIN_INDEX):
        jac[:, N_CL + row, col] = 1.0
    return jac


def trim_point(name: str, params: Params, gains: np.ndarray | None = None,
               d: np.ndarray | None = None) -> TrimPoint:
    """Solve trim point ``name`` (hover | forward | banked) for ``gains`` (default: the manual gains).

    Raises :class:`TrimError` when the manoeuvre is out of reach (see module docstring)."""
    spec = trim_spec(name, params)
    gains = params.gains.to_vector() if gains is None else np.asarray(gains, dtype=float).reshape(-1)
    if gains.shape != (layout.N_GAINS,) or not np.all(np.isfinite(gains)):
        raise ValueError(f"gains must be {layout.N_GAINS} finite numbers ({', '.join(layout.GAINS)})")
    model = closed_loop_model(params, d)
    dvec = np.asarray(model.d)
    if spec.rotation != 0.0 and (np.any(dvec[[0, 1]] != 0) or np.any(dvec[[6, 7]] != 0)):
        raise TrimError("banked: a horizontal wind or external force breaks the turn's rotational symmetry")
    w, res = _newton(model, _initial_guess(spec, params, gains), gains, spec)
    if not res < 1e-9:
        raise TrimError(f"{name}: the trim did not converge (residual {res:.3g}); the manoeuvre is out of reach")
    s, r = w[:N_CL], w[N_CL:]
    _, thrusts, aux = model.step(s, r, gains)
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
        name=name, x=s[: layout.N_STATE].copy(), ctrl=s[layout.N_STATE:].copy(), ref=r.copy(),
        thrusts=thrusts, gains=gains.copy(), d=dvec.copy(), spec=spec, dt=params.controller.dt,
        residual=res, aux=aux,
    )


def all_trims(params: Params, gains: np.ndarray | None = None) -> dict[str, TrimPoint]:
    """The three trim points (hover, forward, banked) for ``gains``."""
    return {name: trim_point(name, params, gains) for name in TRIM_NAMES}
