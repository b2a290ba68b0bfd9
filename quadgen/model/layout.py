"""Vector layouts shared by the symbolic model, every generated backend and the tools around them.

Every array that crosses a function boundary (state, controller state, reference, gains, disturbance,
auxiliary outputs) is a flat vector whose element order is fixed here, once.  Generated code, the
simulator, the RL environment and the PX4 glue all index through these names.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np

#: Plant state x (docs/spec.md section 1): NED position, NED velocity, ZYX Euler angles, FRD body rates.
STATE: Final[tuple[str, ...]] = (
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
)
#: Controller state: backward-Euler filter states of the four filtered derivatives (eq 11, eq 13):
#: the outer loop's x and y rate errors and the inner loop's roll and pitch Euler-rate errors; then
#: the velocity loop's integrators (NED, m/s^2: the acceleration they add to V, docs/controller.md
#: "Integral action"), zero and never moving for the paper's controller (k_I = 0).
CTRL_STATE: Final[tuple[str, ...]] = ("zf_x", "zf_y", "zf_phi", "zf_theta", "i_x", "i_y", "i_z")
#: The filter states and the integrator states of CTRL_STATE.
FILTER_STATE: Final[tuple[str, ...]] = CTRL_STATE[:4]
INTEGRATOR_STATE: Final[tuple[str, ...]] = CTRL_STATE[4:]
#: Reference (PX4 trajectory_setpoint semantics, docs/controller.md): position (NED), yaw, then the
#: velocity and acceleration feed-forward (NED).  NaN means "not controlled": a NaN position drops
#: that axis's position term, a NaN velocity its feed-forward (and, with the position also NaN, the
#: velocity loop), a NaN acceleration its feed-forward, a NaN yaw holds the measured heading.  The
#: paper's task (eqs 9-11) has no feed-forward: it flies with velocity and acceleration zero.
REF: Final[tuple[str, ...]] = (
    "x_r", "y_r", "z_r", "psi_r", "vx_r", "vy_r", "vz_r", "ax_r", "ay_r", "az_r",
)
#: The paper's reference: position and yaw (the first four entries of REF).
N_REF_POSE: Final[int] = 4
#: Full gain vector: table 4 (the inner loop's five are the tuned ones), then the integral gains of the
#: velocity loop (1/s: acceleration per second per m/s of velocity error), zero in the paper's
#: controller and set by the deployable one (quadgen/data/controllers/).
#: The velocity loop's integral gains (the last of GAINS): zero is allowed (no integral action).
INTEGRAL_GAINS: Final[tuple[str, ...]] = ("kI_z", "kI_xy")
GAINS: Final[tuple[str, ...]] = (
    "kP1_z", "kP2_z", "kP1_xy", "kP2_xy", "kD_xy",
    "kP1_att", "kP1_psi", "kP2_att", "kP2_psi", "kD_att",
) + INTEGRAL_GAINS
#: Action order (docs/spec.md section 5): A = [n_P1,phi-theta, n_P1,psi, n_P2,phi-theta, n_P2,psi, n_D,phi-theta].
TUNED_GAINS: Final[tuple[str, ...]] = ("kP1_att", "kP1_psi", "kP2_att", "kP2_psi", "kD_att")
TUNED_INDEX: Final[tuple[int, ...]] = tuple(GAINS.index(g) for g in TUNED_GAINS)
#: Disturbance input d of the plant (docs/spec.md section 7): wind velocity (NED, m/s), linear rotor-drag
#: coefficients (acceleration per airspeed, 1/s) in the body xy plane and along body z, rotor inertia
#: for the gyroscopic torque (kg m^2), an external force on the airframe (NED, N), and the share of
#: each motor's thrust lost (motors in PX4 Quad-X order; 0 a healthy motor, 0.2 one that gives 80 % of
#: the thrust commanded of it: a damaged propeller or a weak ESC).
DIST: Final[tuple[str, ...]] = (
    "wind_n", "wind_e", "wind_d", "drag_xy", "drag_z", "rotor_inertia", "f_n", "f_e", "f_d",
    "loss_1", "loss_2", "loss_3", "loss_4",
)
#: The per-motor thrust losses of DIST.
MOTOR_LOSS: Final[tuple[str, ...]] = DIST[9:13]
#: Model constants P (vehicle and controller), the trailing input of every parametric function.
PARAMS: Final[tuple[str, ...]] = (
    "m", "l", "Ixx", "Iyy", "Izz", "Tmax", "cD_cL", "b", "g", "N", "dt", "tilt_max", "quadratic_pwm",
    "vel_max_xy", "vel_max_up", "vel_max_down", "int_max_xy", "int_max_z",
    "acc_brake_xy",
)
#: Auxiliary controller outputs.
AUX: Final[tuple[str, ...]] = (
    "tau_T", "tau_R", "tau_P", "tau_Y",          # virtual inputs, eq (6)
    "phi_r", "theta_r",                           # outer-loop attitude references, eq (10)
    "e_phi", "e_theta", "e_psi",                  # attitude error e_eta = eta_r - eta (yaw wrapped)
    "v_phi", "v_theta", "v_psi",                  # inner-loop virtual control, eq (13)
    "T_total", "M_p", "M_q", "M_r",               # commanded thrust and body torques (before saturation)
    "pwm1", "pwm2", "pwm3", "pwm4",               # PWM in microseconds of the saturated motor thrusts
    "saturated",                                  # 1.0 where the mixer had to desaturate (collective
                                                  # shifted or torques reduced to fit [0, Tmax])
    "bad_input",                                  # 1.0 where a measurement, reference or filter state was
                                                  # not finite or outside the envelope (model/envelope.py)
                                                  # and was replaced (see controller_step); a NaN
                                                  # reference element is "not controlled", not bad
)

#: Run-time guard of the deployed agent (model/guard.py): exponentially weighted ||e_eta||^2 and
#: saturation share, and the weight w in [0, 1] of the agent's action.
GUARD_STATE: Final[tuple[str, ...]] = ("guard_err2", "guard_sat", "guard_weight")

#: The agent's observation S, by kind (quadgen/model/observation.py): what each of its 12 elements is.
OBSERVATIONS: Final[dict[str, tuple[str, ...]]] = {
    "paper": ("x", "y", "z", "phi", "theta", "psi", "e_x", "e_y", "e_z", "e_phi", "e_theta", "e_psi"),
    "tracking": ("e_fwd", "e_right", "e_down", "e_phi", "e_theta", "e_psi",
                 "v_fwd", "v_right", "v_down", "p", "q", "r"),
    "history": ("e_fwd", "e_right", "e_down", "e_phi", "e_theta", "e_psi",
                "v_fwd", "v_right", "v_down", "m_phi", "m_theta", "m_psi"),
}
#: The observation kinds with a memory of the recent flight (model/observation.py, observation_memory):
#: their last N_MEMORY elements are the memory, carried from one agent step to the next.
MEMORY_KINDS: Final[tuple[str, ...]] = ("history",)
N_MEMORY: Final[int] = 3

N_STATE: Final[int] = len(STATE)
N_CTRL: Final[int] = len(CTRL_STATE)
N_REF: Final[int] = len(REF)
N_GAINS: Final[int] = len(GAINS)
N_TUNED: Final[int] = len(TUNED_GAINS)
N_DIST: Final[int] = len(DIST)
N_PARAMS: Final[int] = len(PARAMS)
N_AUX: Final[int] = len(AUX)
N_MOTORS: Final[int] = 4
N_OBS: Final[int] = 12
assert all(len(names) == N_OBS for names in OBSERVATIONS.values())
N_GUARD: Final[int] = len(GUARD_STATE)


def idx(names: tuple[str, ...], name: str) -> int:
    """Index of ``name`` in a layout, with a clear error for a wrong name."""
    try:
        return names.index(name)
    except ValueError:
        raise KeyError(f"{name!r} is not one of {', '.join(names)}") from None


def full_reference(ref: Any) -> np.ndarray:
    """A reference in the full layout REF from the paper's pose [x_r, y_r, z_r, psi_r] (..., 4):
    velocity and acceleration feed-forward zero.  A full (..., N_REF) reference passes unchanged."""
    arr = np.asarray(ref, dtype=float)
    if arr.shape[-1] == N_REF:
        return arr
    if arr.shape[-1] != N_REF_POSE:
        raise ValueError(f"a reference has {N_REF_POSE} (pose) or {N_REF} elements, got shape {arr.shape}")
    pad = [(0, 0)] * (arr.ndim - 1) + [(0, N_REF - N_REF_POSE)]
    return np.pad(arr, pad)
