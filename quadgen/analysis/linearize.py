"""Linearisation of the discrete closed loop (CasADi jacobians -> python-control) and its modes.

Discrete closed loop (one controller period dt, see :mod:`quadgen.analysis.trim`):

    s_{k+1} = F(s_k, r_k),  s = (x (12, layout.STATE), ctrl_state (4, layout.CTRL_STATE)
                                 [, motors (4) with a motor lag]),  r (layout.REF)

F is the registry's closed_loop_step without noise: the motor thrusts T(s, r) of controller_step
(outer loop eqs 9-11, inner loop eq 13 with the backward-Euler filtered derivative, feedback
linearisation eq 12, mixer eq 5) through the motor law (``motor_step``, eq M3 of
quadgen/model/motor.py, with the factor ``lag`` of eq M2; no lag and no motor states for tau = 0)
into plant_step, the lagged thrusts held over the period.  At a trim (s*, r*) with rigid motion g (linear part G) the
moving-frame linearisation is

    A = G^-1 dF/ds,   B = G^-1 dF/dr   (G = I at hover and in forward flight),

returned as ``control.StateSpace(A, B, C, D, dt)`` with state, input and output names
(:func:`closed_loop_statespace` is the one-call API).  Modes: discrete poles z_i mapped by
s_i = log(z_i) / dt, natural frequency w_n = |s_i|, damping zeta = -Re(s_i) / |s_i|.

Loop transfer at the plant input and its margins: :mod:`quadgen.analysis.margins`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from quadgen.analysis.trim import (
    CL_STATE,
    N_CL,
    ClosedLoopModel,
    TrimPoint,
    closed_loop_expr,
    closed_loop_model,
    closed_loop_states,
    frame_linear_part_sx,
    trim_point,
)
from quadgen.model import layout
from quadgen.model.functions import build
from quadgen.model.motor import rate_jacobians
from quadgen.model.params import Params, load_params

if TYPE_CHECKING:
    import control

#: Default outputs of the closed-loop StateSpace: position and Euler angles.
DEFAULT_OUTPUTS: tuple[str, ...] = ("x", "y", "z", "phi", "theta", "psi")
#: Loop-breaking channels at the plant input (body torques, collective thrust) and their index in
#: allocation's output [T_total, M_p, M_q, M_r].
CHANNELS: tuple[str, ...] = ("roll", "pitch", "yaw", "thrust")
CHANNEL_INDEX: dict[str, int] = {"thrust": 0, "roll": 1, "pitch": 2, "yaw": 3}


def channel_vector(channel: str) -> np.ndarray:
    """Unit vector (4) selecting ``channel`` in allocation's output [T_total, M_p, M_q, M_r]."""
    if channel not in CHANNEL_INDEX:
        raise ValueError(f"unknown channel {channel!r}: choose one of {', '.join(CHANNELS)}")
    e = np.zeros(4)
    e[CHANNEL_INDEX[channel]] = 1.0
    return e


# --------------------------------------------------------------------------------------------------
# Symbolic jacobians


@dataclass(frozen=True)
class JacobianFunctions:
    """CasADi functions behind the linearisation (SX, one parameter set and disturbance, with or without
    motor states; ``lag``, the factor of eq M2, is an input of each closed-loop function).

    - ``ab(s, r, gains, alpha, lag) -> (A, B, s_next)``: moving-frame discrete closed loop, alpha = g's
      rotation per period (0 for hover / forward), and F(s, r) itself.
    - ``loop(s, r, gains, alpha, lag, e) -> (A_o, B_o, C_o)``: the loop cut at the plant input in the
      channel selected by the unit vector e (4, :func:`channel_vector`): state-space of G_j (no
      feedthrough: what the motors deliver at step k depends on the state at step k only).
    - ``loop_bc(s, r, gains, alpha, lag, e) -> (B_o, C_o)``: the same cut, input and output maps only
      (A_o = A - B_o C_o follows from the closed loop).
    - ``plant(x, T, d) -> (A_c, B_c)``: continuous plant jacobians (plant_rhs).
    - ``ctrl(s, r, gains, lag) -> (K_s, K_r, u)``: jacobians of u = (motors_next, ctrl_next) (4 + 4),
      what the controller and the motor lag hand on, in s and r, dense.
    - ``plant_step(x, T) -> (P_x, P_T, x_next)``: the discrete plant (RK4 over dt) and its jacobians.
    - ``noise(s, r, gains, alpha, lag) -> (B_n, C_T, D_T)``: the measurement noise n (12, added to the
      state the controller sees): B_n = G^-1 dF/dn, and the motor command T_cmd's jacobians in s and n.

    With these, A = G^-1 [[P_x E + P_T K_s,m], [K_s,ctrl], [K_s,m]] (E = [I_12 0], the last block only
    with motor states) and B likewise from K_r: the same matrices as ``ab`` (tests check it), assembled
    from the controller's jacobians at many gain vectors and the plant's at the trim (see certify.py).
    """

    model: ClosedLoopModel
    ab: ca.Function
    loop: ca.Function
    loop_bc: ca.Function
    plant: ca.Function
    ctrl: ca.Function
    plant_step: ca.Function
    noise: ca.Function


def jacobian_functions(params: Params, d: np.ndarray | None = None, motors: bool = False) -> JacobianFunctions:
    """Build (and cache) the jacobian functions for ``params``, plant disturbance ``d`` and with or
    without motor states."""
    model = closed_loop_model(params, d, motors)
    return _jacobian_functions(model)


@lru_cache(maxsize=8)
def _jacobian_functions(model: ClosedLoopModel) -> JacobianFunctions:
    reg = model.registry
    n_s = model.n_s
    s, r = ca.SX.sym("s", n_s), ca.SX.sym("r", layout.N_REF)
    gains, alpha, lag = ca.SX.sym("gains", layout.N_GAINS), ca.SX.sym("alpha"), ca.SX.sym("lag")
    d = ca.DM(list(model.d))
    ginv = frame_linear_part_sx(-alpha, n_s)
    noise = ca.SX.sym("noise", layout.N_STATE)
    cl = closed_loop_expr(reg, s, r, gains, d, lag, model.motors, noise)
    s_next = ca.substitute(cl["s_next"], noise, ca.DM.zeros(layout.N_STATE))
    a_mat = ca.mtimes(ginv, ca.jacobian(s_next, s))
    b_mat = ca.mtimes(ginv, ca.jacobian(s_next, r))
    ab = ca.Function("cl_ab", [s, r, gains, alpha, lag], [a_mat, b_mat, s_next],
                     ["s", "r", "gains", "alpha", "lag"], ["A", "B", "s_next"])
    zero_n = ca.DM.zeros(layout.N_STATE)
    b_n = ca.substitute(ca.mtimes(ginv, ca.jacobian(cl["s_next"], noise)), noise, zero_n)
    c_t = ca.substitute(ca.jacobian(cl["T_cmd"], s), noise, zero_n)
    d_t = ca.substitute(ca.jacobian(cl["T_cmd"], noise), noise, zero_n)
    noise_fn = ca.Function("cl_noise", [s, r, gains, alpha, lag], [ca.densify(b_n), ca.densify(c_t), ca.densify(d_t)],
                           ["s", "r", "gains", "alpha", "lag"], ["B_n", "C_T", "D_T"])

    # Loop cut at the plant input (after the motor lag), channel e of [T_total, M_p, M_q, M_r].
    e, w = ca.SX.sym("e", 4), ca.SX.sym("w")
    x = s[: layout.N_STATE]
    m_next = ca.substitute(cl["motors_next"], noise, zero_n)
    u = reg["allocation"](m_next)                        # [T_total, M_p, M_q, M_r] the motors deliver
    y = ca.dot(e, u)
    u_plant = u - e * y + e * w
    x_next = reg["plant_step"](x, reg["motor_thrusts"](u_plant[0], u_plant[1:4]), d)
    sn = ca.vertcat(x_next, s_next[layout.N_STATE:])
    # Evaluate at w = the trim's value: substitute after differentiating.
    a_o = ca.substitute(ca.mtimes(ginv, ca.jacobian(sn, s)), w, y)
    b_o = ca.substitute(ca.mtimes(ginv, ca.jacobian(sn, w)), w, y)
    c_o = ca.jacobian(y, s)
    loop = ca.Function("cl_loop", [s, r, gains, alpha, lag, e], [a_o, b_o, c_o],
                       ["s", "r", "gains", "alpha", "lag", "e"], ["A", "B", "C"])
    loop_bc = ca.Function("cl_loop_bc", [s, r, gains, alpha, lag, e], [ca.densify(b_o), ca.densify(c_o)],
                          ["s", "r", "gains", "alpha", "lag", "e"], ["B", "C"], {"cse": True})
    u_ctrl = ca.vertcat(m_next, s_next[layout.N_STATE: N_CL])
    ctrl_fn = ca.Function("ctrl_jac", [s, r, gains, lag],
                          [ca.densify(ca.jacobian(u_ctrl, s)), ca.densify(ca.jacobian(u_ctrl, r)), u_ctrl],
                          ["s", "r", "gains", "lag"], ["K_s", "K_r", "u"], {"cse": True})
    xp, tp = ca.SX.sym("x", layout.N_STATE), ca.SX.sym("T", layout.N_MOTORS)
    xp_next = reg["plant_step"](xp, tp, d)
    plant_step = ca.Function("plant_step_jac", [xp, tp],
                             [ca.densify(ca.jacobian(xp_next, xp)), ca.densify(ca.jacobian(xp_next, tp)), xp_next],
                             ["x", "T"], ["P_x", "P_T", "x_next"], {"cse": True})

    xs, ts, ds = ca.SX.sym("x", layout.N_STATE), ca.SX.sym("T", layout.N_MOTORS), ca.SX.sym("d", layout.N_DIST)
    f = reg["plant_rhs"](xs, ts, ds)
    plant = ca.Function("plant_jac", [xs, ts, ds], [ca.jacobian(f, xs), ca.jacobian(f, ts)],
                        ["x", "T", "d"], ["A", "B"])
    return JacobianFunctions(model=model, ab=ab, loop=loop, loop_bc=loop_bc, plant=plant, ctrl=ctrl_fn,
                             plant_step=plant_step, noise=noise_fn)


def trim_jacobians(trim: TrimPoint, params: Params) -> JacobianFunctions:
    """The jacobian functions matching a trim point (its disturbance, with or without motor states)."""
    return jacobian_functions(params, trim.d, trim.has_motors)


# --------------------------------------------------------------------------------------------------
# Gains


def tuned_to_full(params: Params, tuned: np.ndarray) -> np.ndarray:
    """Full gain vector (10) with the five tuned gains (layout.TUNED_GAINS order) replaced."""
    k = params.gains.to_vector()
    k[list(layout.TUNED_INDEX)] = np.asarray(tuned, dtype=float)
    return k


def gains_from_action(params: Params, action: np.ndarray, a: float | None = None) -> np.ndarray:
    """Eq (22) through the registry's ``gains_from_action``: k = k0 (1 + a n), full gain vector (10)."""
    a = params.agent.gain_law_a if a is None else a
    full, _ = build(params)["gains_from_action"](params.gains.to_vector(), np.asarray(action, dtype=float), a)
    return np.asarray(full, dtype=float).ravel()


# --------------------------------------------------------------------------------------------------
# Discrete closed loop


@dataclass(frozen=True)
class Linearization:
    """Discrete moving-frame linearisation of the closed loop at a trim point."""

    trim: TrimPoint
    gains: np.ndarray
    A: np.ndarray      # (n_s, n_s): n_s = 16, or 20 with motor states
    B: np.ndarray      # (n_s, N_REF), input = reference perturbation (moving frame)
    sys: control.StateSpace

    @property
    def dt(self) -> float:
        """Controller period (s)."""
        return self.trim.dt

    @property
    def states(self) -> tuple[str, ...]:
        """Names of the closed-loop state."""
        return self.trim.states

    @property
    def spectral_radius(self) -> float:
        """max |eig(A)|: the loop is asymptotically stable iff it is below 1."""
        return float(np.max(np.abs(np.linalg.eigvals(self.A))))


def output_matrix(outputs: tuple[str, ...] = DEFAULT_OUTPUTS, states: tuple[str, ...] = CL_STATE) -> np.ndarray:
    """C selecting closed-loop states by name (layout.STATE + layout.CTRL_STATE [+ motor states])."""
    c = np.zeros((len(outputs), len(states)))
    for i, name in enumerate(outputs):
        if name not in states:
            raise ValueError(f"unknown output {name!r}: choose closed-loop states ({', '.join(states)})")
        c[i, states.index(name)] = 1.0
    return c


def linearize(trim: TrimPoint, params: Params, gains: np.ndarray | None = None,
              outputs: tuple[str, ...] = DEFAULT_OUTPUTS) -> Linearization:
    """CasADi jacobians of the discrete closed loop at ``trim`` -> ``control.StateSpace(A, B, C, 0, dt)``.

    The motor lag is the trim's (``trim_point(..., motor_tau_s=tau)``).  ``gains`` default to the trim's
    own; a trim whose equilibrium depends on the gains (the turn's yaw lag) should be re-solved for
    other gains (``trim_point(name, params, gains)``)."""
    import control

    fns = trim_jacobians(trim, params)
    k = trim.gains if gains is None else np.asarray(gains, dtype=float)
    a_dm, b_dm, _ = fns.ab(trim.s, trim.ref, k, trim.rotation, trim.lag)
    a_mat, b_mat = np.asarray(a_dm), np.asarray(b_dm)
    outputs = tuple(outputs)
    c_mat = output_matrix(outputs, trim.states)
    sys = control.StateSpace(
        a_mat, b_mat, c_mat, np.zeros((len(outputs), layout.N_REF)), trim.dt,
        states=list(trim.states), inputs=list(layout.REF), outputs=list(outputs), name=f"closed_loop_{trim.name}",
    )
    return Linearization(trim=trim, gains=k, A=a_mat, B=b_mat, sys=sys)


def closed_loop_statespace(at: str = "hover", params: Params | None = None, gains: np.ndarray | None = None,
                           motor_tau_s: float = 0.0, outputs: tuple[str, ...] = DEFAULT_OUTPUTS,
                           feedforward: bool = False, d: np.ndarray | None = None) -> control.StateSpace:
    """The discrete closed loop at a trim point as a ``control.StateSpace``, in one call.

    ``at``: ``"hover"``, ``"forward"`` or ``"banked"`` (:mod:`quadgen.analysis.trim`); ``params``:
    default the shipped parameters; ``gains``: full gain vector (layout.GAINS), default the manual
    gains; ``motor_tau_s``: first-order motor time constant (s), 0 = no lag (16 states), > 0 adds the
    four motor thrusts as states (20); ``outputs``: closed-loop state names.

    The result is discrete (``sys.dt`` = the controller period) with named states (layout.STATE,
    layout.CTRL_STATE, motor1..motor4), inputs (layout.REF: perturbations of the reference, in the
    frame moving with the trim) and outputs; ``sys.A, sys.B, sys.C, sys.D`` are numpy arrays::

        from quadgen.analysis.linearize import closed_loop_statespace
        import control
        sys = closed_loop_statespace("hover", motor_tau_s=0.05)
        control.poles(sys); control.step_response(sys[sys.output_labels.index("z"), 2])

    Raises :class:`quadgen.analysis.trim.TrimError` for an unreachable trim and ValueError for bad
    gains, motor time constant or output names."""
    params = load_params() if params is None else params
    trim = trim_point(at, params, gains, d=d, motor_tau_s=motor_tau_s, feedforward=feedforward)
    return linearize(trim, params, outputs=outputs).sys


# --------------------------------------------------------------------------------------------------
# Modes


@dataclass(frozen=True)
class Mode:
    """One closed-loop pole: discrete z, its continuous equivalent s = log(z)/dt, w_n, zeta."""

    z: complex
    s: complex
    wn: float          # rad/s
    zeta: float
    state: str         # the state with the largest participation factor

    def as_dict(self) -> dict[str, float | str]:
        """JSON-friendly description."""
        return {"z_re": self.z.real, "z_im": self.z.imag, "abs_z": abs(self.z), "s_re": self.s.real,
                "s_im": self.s.imag, "wn_rad_s": self.wn, "zeta": self.zeta, "state": self.state}


def discrete_to_continuous(z: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s = log(z) / dt, w_n = |s|, zeta = -Re(s)/|s| (zeta = 1 for s = 0 would be undefined: NaN)."""
    z = np.asarray(z, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) / dt
        wn = np.abs(s)
        zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1.0), np.nan)
    return s, wn, zeta


def modes(a_mat: np.ndarray, dt: float, names: tuple[str, ...] | None = None) -> list[Mode]:
    """Poles of A with damping and natural frequency, sorted by |z| (slowest first), each labelled by
    the state of largest participation factor |v_ki w_ik| (right/left eigenvectors)."""
    if names is None:
        names = closed_loop_states(a_mat.shape[0] > N_CL)
    z, vr = np.linalg.eig(a_mat)
    try:
        wl = np.linalg.inv(vr)
        part = np.abs(vr * wl.T)
    except np.linalg.LinAlgError:
        part = np.abs(vr)
    s, wn, zeta = discrete_to_continuous(z, dt)
    order = np.argsort(-np.abs(z))
    return [Mode(complex(z[i]), complex(s[i]), float(wn[i]), float(zeta[i]), names[int(np.argmax(part[:, i]))])
            for i in order]


# --------------------------------------------------------------------------------------------------
# Continuous models


def continuous_plant(trim: TrimPoint, params: Params) -> control.StateSpace:
    """Continuous plant at the trim: x_dot = f(x, T, d) (plant_rhs), inputs the four motor thrusts.

    In the rotating frame of the turn the generator of the rotation is subtracted (A_c - Omega S, with
    S the infinitesimal rotation of (x, y) and (vx, vy)); at hover and in forward flight A_c = df/dx.
    The open-loop plant has the rigid-body integrators (poles at 0).  With a motor lag (the trim's
    motor_tau_s > 0) the motor thrusts are states of the continuous motor law (eq M1, its Jacobians:
    :func:`quadgen.model.motor.rate_jacobians`), and the inputs the commands."""
    import control

    fns = trim_jacobians(trim, params)
    a_dm, b_dm = fns.plant(trim.x, trim.thrusts, trim.d)
    a_c, b_c = np.asarray(a_dm), np.asarray(b_dm)
    om = trim.spec.turn_rate
    if om:
        gen = np.zeros((layout.N_STATE, layout.N_STATE))
        for i, j in ((0, 1), (3, 4)):
            gen[i, j], gen[j, i] = -1.0, 1.0
        a_c = a_c - om * gen
    nm = layout.N_MOTORS
    states = list(layout.STATE)
    inputs = [f"T{i + 1}" for i in range(nm)]
    if trim.has_motors:
        a_m, b_m = rate_jacobians(trim.motor_tau_s)
        a_c = np.block([[a_c, b_c], [np.zeros((nm, layout.N_STATE)), a_m]])
        b_c = np.vstack([np.zeros((layout.N_STATE, nm)), b_m])
        states += list(closed_loop_states(True)[N_CL:])
        inputs = [f"T{i + 1}_cmd" for i in range(nm)]
    n = len(states)
    return control.StateSpace(
        a_c, b_c, np.eye(n), np.zeros((n, nm)),
        states=states, inputs=inputs, outputs=states, name=f"plant_{trim.name}",
    )


#: States of the continuous attitude loop.
ATTITUDE_STATES: tuple[str, ...] = ("phi", "theta", "psi", "p", "q", "r", "zeta_phi", "zeta_theta")


@lru_cache(maxsize=8)
def _attitude_loop_function(params: Params) -> ca.Function:
    reg = build(params)
    v_ = params.vehicle
    n_f = params.controller.derivative_filter_N
    xa = ca.SX.sym("xa", 8)
    eta_r = ca.SX.sym("eta_r", 3)
    gains = ca.SX.sym("gains", layout.N_GAINS)
    kp1a, kp1y, kp2a, kp2y, kda = gains[5], gains[6], gains[7], gains[8], gains[9]
    eta, omega, zeta = xa[0:3], xa[3:6], xa[6:8]
    x = ca.vertcat(0, 0, -params.trajectory.altitude_m, 0, 0, 0, eta, omega)
    cth = ca.cos(eta[1])
    w_inv = ca.vertcat(
        ca.horzcat(1, ca.sin(eta[0]) * ca.sin(eta[1]) / cth, ca.cos(eta[0]) * ca.sin(eta[1]) / cth),
        ca.horzcat(0, ca.cos(eta[0]), -ca.sin(eta[0])),
        ca.horzcat(0, ca.sin(eta[0]) / cth, ca.cos(eta[0]) / cth),
    )
    eta_dot = ca.mtimes(w_inv, omega)
    k1 = ca.vertcat(kp1a, kp1a, kp1y)
    e_rate = k1 * (eta_r - eta) - eta_dot                        # eq (13) rate error
    deriv = n_f * (e_rate[0:2] - zeta)                           # k_D N s/(s+N): D = N (e - zeta)
    v = ca.vertcat(kp2a * e_rate[0] + kda * deriv[0], kp2a * e_rate[1] + kda * deriv[1], kp2y * e_rate[2])
    m_b = reg["feedback_linearization"](eta, eta_dot, omega, v)  # eq (12)
    total = v_.m * v_.g / (ca.cos(eta[0]) * cth)
    thrusts = reg["motor_thrusts"](total, m_b)
    xdot = reg["plant_rhs"](x, thrusts, ca.DM.zeros(layout.N_DIST))
    rhs = ca.vertcat(xdot[6:12], n_f * (e_rate[0:2] - zeta))    # zeta_dot = N (e - zeta)
    return ca.Function("attitude_loop", [xa, eta_r, gains],
                       [ca.jacobian(rhs, xa), ca.jacobian(rhs, eta_r)], ["xa", "eta_r", "gains"], ["A", "B"])


def continuous_attitude_loop(params: Params, gains: np.ndarray | None = None,
                             eta: np.ndarray | None = None, omega: np.ndarray | None = None) -> control.StateSpace:
    """Continuous closed attitude loop from the CasADi model: plant_rhs (rotational part) driven by the
    feedback-linearising torque of eq (12) with the continuous PD of eq (13) and the filter
    k_D N s/(s+N) realised as zeta_dot = N (e - zeta), D = N (e - zeta).  Input eta_r, output eta.

    Under exact feedback linearisation eta_dd = v, so the loop is linear: per roll/pitch axis its poles
    are the roots of s^3 + (N + k_P2 + k_D N) s^2 + (k_P1 (k_P2 + k_D N) + k_P2 N) s + k_P1 k_P2 N,
    for yaw of s^2 + k_P2 s + k_P1 k_P2 (derivation in tests/test_linearize.py)."""
    import control

    k = params.gains.to_vector() if gains is None else np.asarray(gains, dtype=float)
    xa = np.zeros(8)
    if eta is not None:
        xa[0:3] = eta
    if omega is not None:
        xa[3:6] = omega
    a_dm, b_dm = _attitude_loop_function(params)(xa, xa[0:3], k)
    c = np.zeros((3, 8))
    c[0, 0] = c[1, 1] = c[2, 2] = 1.0
    return control.StateSpace(np.asarray(a_dm), np.asarray(b_dm), c, np.zeros((3, 3)),
                              states=list(ATTITUDE_STATES), inputs=["phi_r", "theta_r", "psi_r"],
                              outputs=["phi", "theta", "psi"], name="attitude_loop")
