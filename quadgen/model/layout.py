"""Vector layouts shared by the symbolic model, every generated backend and the tools around them.

Every array that crosses a function boundary (state, controller state, reference, gains, disturbance,
auxiliary outputs) is a flat vector whose element order is fixed here, once.  Generated code, the
simulator, the RL environment and the PX4 glue all index through these names.
"""

from __future__ import annotations

from typing import Final

#: Plant state x (SPEC section 1): NED position, NED velocity, ZYX Euler angles, FRD body rates.
STATE: Final[tuple[str, ...]] = (
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
)
#: Controller state: backward-Euler filter states of the four filtered derivatives (eq 11, eq 13):
#: the outer loop's x and y rate errors and the inner loop's roll and pitch Euler-rate errors.
CTRL_STATE: Final[tuple[str, ...]] = ("zf_x", "zf_y", "zf_phi", "zf_theta")
#: Reference: position (NED) and yaw.
REF: Final[tuple[str, ...]] = ("x_r", "y_r", "z_r", "psi_r")
#: Full gain vector (table 4).  The last five entries of the inner loop are the tuned ones.
GAINS: Final[tuple[str, ...]] = (
    "kP1_z", "kP2_z", "kP1_xy", "kP2_xy", "kD_xy",
    "kP1_att", "kP1_psi", "kP2_att", "kP2_psi", "kD_att",
)
#: Action order (SPEC section 5): A = [n_P1,phi-theta, n_P1,psi, n_P2,phi-theta, n_P2,psi, n_D,phi-theta].
TUNED_GAINS: Final[tuple[str, ...]] = ("kP1_att", "kP1_psi", "kP2_att", "kP2_psi", "kD_att")
TUNED_INDEX: Final[tuple[int, ...]] = tuple(GAINS.index(g) for g in TUNED_GAINS)
#: Disturbance input d of the plant (SPEC section 7): wind velocity (NED, m/s), linear rotor-drag
#: coefficients (acceleration per airspeed, 1/s) in the body xy plane and along body z, rotor inertia
#: for the gyroscopic torque (kg m^2), and an external force on the airframe (NED, N).
DIST: Final[tuple[str, ...]] = (
    "wind_n", "wind_e", "wind_d", "drag_xy", "drag_z", "rotor_inertia", "f_n", "f_e", "f_d",
)
#: Model constants P (vehicle and controller), the trailing input of every parametric function.
PARAMS: Final[tuple[str, ...]] = (
    "m", "l", "Ixx", "Iyy", "Izz", "Tmax", "cD_cL", "b", "g", "N", "dt", "tilt_max", "quadratic_pwm",
)
#: Auxiliary controller outputs.
AUX: Final[tuple[str, ...]] = (
    "tau_T", "tau_R", "tau_P", "tau_Y",          # virtual inputs, eq (6)
    "phi_r", "theta_r",                           # outer-loop attitude references, eq (10)
    "e_phi", "e_theta", "e_psi",                  # attitude error e_eta = eta_r - eta (yaw wrapped)
    "v_phi", "v_theta", "v_psi",                  # inner-loop virtual control, eq (13)
    "T_total", "M_p", "M_q", "M_r",               # commanded thrust and body torques (before saturation)
    "pwm1", "pwm2", "pwm3", "pwm4",               # PWM in microseconds of the saturated motor thrusts
    "saturated",                                  # 1.0 where any motor thrust was clipped to [0, Tmax]
    "bad_input",                                  # 1.0 where a measurement, reference or filter state was
                                                  # not finite and was replaced (see controller_step)
)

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


def idx(names: tuple[str, ...], name: str) -> int:
    """Index of ``name`` in a layout, with a clear error for a wrong name."""
    try:
        return names.index(name)
    except ValueError:
        raise KeyError(f"{name!r} is not one of {', '.join(names)}") from None
