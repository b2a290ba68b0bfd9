"""Model self-check: hover trim and the closed-loop attitude poles with the manual gains."""

from __future__ import annotations

from dataclasses import dataclass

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


def report(model: dict[str, ca.Function], params: Params) -> str:
    """Human-readable self-check: hover trim and attitude poles (z and s = log(z)/dt)."""
    trim = hover_trim(model, params)
    lines = ["quadgen model self-check", "", "Hover trim (2 m, manual gains):"]
    for i, (t, p) in enumerate(zip(trim.thrusts, trim.pwm, strict=True), start=1):
        lines.append(f"  motor {i}: T = {t:.4f} N   PWM = {p:.1f} us")
    lines += ["", f"Closed-loop attitude poles (discrete z at {params.controller.rate_hz:.0f} Hz, and s = ln(z)/dt):"]
    dt = params.controller.dt
    for axis, poles in attitude_poles(model, params).items():
        for z in sorted(poles, key=lambda v: abs(v)):
            s = np.log(complex(z)) / dt
            lines.append(f"  {axis:5s} z = {z.real:+.6f}{z.imag:+.6f}j   s = {s.real:+9.3f}{s.imag:+9.3f}j rad/s")
    return "\n".join(lines)
