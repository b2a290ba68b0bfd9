"""Model self-check: hover trim and the closed-loop attitude poles with the manual gains."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from quadgen.model import layout
from quadgen.model.params import Params

#: Indices (state, rate, filter state) of each attitude axis in the 16-vector (x, ctrl_state).
ATTITUDE_AXES: dict[str, list[int]] = {
    "roll": [layout.STATE.index("phi"), layout.STATE.index("p"), 12 + layout.CTRL_STATE.index("zf_phi")],
    "pitch": [layout.STATE.index("theta"), layout.STATE.index("q"), 12 + layout.CTRL_STATE.index("zf_theta")],
    "yaw": [layout.STATE.index("psi"), layout.STATE.index("r")],
}


@dataclass(frozen=True)
class HoverTrim:
    """Per-motor thrust (N) and PWM (us) that hold the vehicle still, and the state they hold."""

    thrusts: np.ndarray
    pwm: np.ndarray
    x: np.ndarray


def hover_trim(model: dict[str, ca.Function], params: Params, altitude: float = 2.0) -> HoverTrim:
    """Hover at ``altitude``: the controller's own command at zero error (checked to be an equilibrium)."""
    x = np.zeros(layout.N_STATE)
    x[2] = -altitude
    ref = layout.full_reference([0.0, 0.0, -altitude, 0.0])
    _, thrusts, aux = model["controller_step"](np.zeros(layout.N_CTRL), x, ref, params.gains.to_vector())
    thrusts = np.array(thrusts).ravel()
    xdot = np.array(model["plant_rhs"](x, thrusts, np.zeros(layout.N_DIST))).ravel()
    if np.abs(xdot).max() > 1e-9:
        raise RuntimeError(f"hover is not an equilibrium of the model: x_dot = {xdot}")
    pwm = np.array(aux).ravel()[layout.AUX.index("pwm1"): layout.AUX.index("pwm4") + 1]
    return HoverTrim(thrusts=thrusts, pwm=pwm, x=x)


def closed_loop_jacobian(model: dict[str, ca.Function], params: Params, trim: HoverTrim, gains=None) -> np.ndarray:
    """Jacobian of one discrete closed-loop step w.r.t. (x, ctrl_state) at the trim (motor lag off)."""
    x, ctrl = ca.SX.sym("x", layout.N_STATE), ca.SX.sym("c", layout.N_CTRL)
    ref = ca.DM(layout.full_reference([trim.x[0], trim.x[1], trim.x[2], trim.x[8]]))
    g = params.gains.to_vector() if gains is None else gains
    out = model["closed_loop_step"](x, ca.DM(trim.thrusts), ctrl, ref, g, ca.DM.zeros(layout.N_DIST),
                                    ca.DM.zeros(layout.N_STATE), 1.0)
    z = ca.vertcat(x, ctrl)
    jac = ca.Function("closed_loop_jacobian", [z], [ca.jacobian(ca.vertcat(out[0], out[2]), z)])
    return np.array(jac(np.concatenate([trim.x, np.zeros(layout.N_CTRL)])))


def attitude_poles(model: dict[str, ca.Function], params: Params) -> dict[str, np.ndarray]:
    """Discrete inner-loop poles per axis (outer loop frozen) at hover, manual gains."""
    jac = closed_loop_jacobian(model, params, hover_trim(model, params))
    return {axis: np.linalg.eigvals(jac[np.ix_(idx, idx)]) for axis, idx in ATTITUDE_AXES.items()}


#: Units of :func:`record`'s values.
UNITS = {"altitude_m": "m", "thrust_N": "N", "pwm_us": "us", "rate_hz": "Hz", "z_real": "1", "z_imag": "1",
         "abs_z": "1", "s_real": "rad/s", "s_imag": "rad/s"}


def record(model: dict[str, ca.Function], params: Params, altitude: float = 2.0) -> dict[str, Any]:
    """The self-check as data (``quadgen selfcheck --json``): the hover trim at ``altitude`` and, per
    attitude axis, the discrete poles z (sorted by |z|) with s = ln(z)/dt; ``stable`` when every |z| < 1."""
    trim = hover_trim(model, params, altitude)
    dt = params.controller.dt
    poles: dict[str, list[dict[str, float]]] = {}
    for axis, zs in attitude_poles(model, params).items():
        poles[axis] = []
        for z in sorted(zs, key=lambda v: abs(v)):
            s = np.log(complex(z)) / dt
            poles[axis].append({"z_real": float(z.real), "z_imag": float(z.imag), "abs_z": float(abs(z)),
                                "s_real": float(s.real), "s_imag": float(s.imag)})
    return {
        "params": params.source, "gains": "manual",
        "hover_trim": {"altitude_m": altitude, "thrust_N": [float(t) for t in trim.thrusts],
                       "pwm_us": [float(p) for p in trim.pwm]},
        "rate_hz": float(params.controller.rate_hz), "attitude_poles": poles,
        "stable": all(p["abs_z"] < 1.0 for ps in poles.values() for p in ps), "units": dict(UNITS),
    }


def report(model: dict[str, ca.Function], params: Params) -> str:
    """Human-readable self-check (the text of :func:`record`): hover trim and attitude poles (z and s = log(z)/dt)."""
    rec = record(model, params)
    trim = rec["hover_trim"]
    lines = ["quadgen model self-check", "", f"Hover trim ({trim['altitude_m']:g} m, manual gains):"]
    for i, (t, p) in enumerate(zip(trim["thrust_N"], trim["pwm_us"], strict=True), start=1):
        lines.append(f"  motor {i}: T = {t:.4f} N   PWM = {p:.1f} us")
    lines += ["", f"Closed-loop attitude poles (discrete z at {rec['rate_hz']:.0f} Hz, and s = ln(z)/dt):"]
    for axis, poles in rec["attitude_poles"].items():
        for z in poles:
            lines.append(f"  {axis:5s} z = {z['z_real']:+.6f}{z['z_imag']:+.6f}j   "
                         f"s = {z['s_real']:+9.3f}{z['s_imag']:+9.3f}j rad/s")
    abs_z = [z["abs_z"] for poles in rec["attitude_poles"].values() for z in poles]
    outside = sum(a >= 1.0 for a in abs_z)
    where = f"All {len(abs_z)} poles inside" if rec["stable"] else f"{outside} of {len(abs_z)} poles on or outside"
    lines += ["", f"{where} the unit circle (largest |z| = {max(abs_z):.6f}): the attitude loop with the manual "
                  f"gains is {'stable' if rec['stable'] else 'NOT stable'}."]
    return "\n".join(lines)
