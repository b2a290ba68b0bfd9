"""The SIH vehicle and the PX4 parameters of a run, from quadgen's parameters.

PX4's SIH (``src/modules/simulation/simulator_sih``) models a Quad-X as

    T_B  = -SIH_T_MAX * sum(u_i) e_z
    M_B  = [SIH_L_ROLL  * SIH_T_MAX * (-u1 + u2 + u3 - u4),
            SIH_L_PITCH * SIH_T_MAX * (+u1 - u2 + u3 - u4),
            SIH_Q_MAX * (+u1 + u2 - u3 - u4)]
    F_a  = -SIH_KDV v_I,   M_a = -SIH_KDW omega_B
    u_i <- u_i + dt / SIH_T_TAU (u_sp_i - u_i)                 (first-order motor lag)

with the motors in PX4's Quad-X order, the order of quadgen's mixer (eq 5).  Matching quadgen's
vehicle (table 3) therefore means: thrust linear in the command (u = T / Tmax, quadgen's linear PWM
map), SIH_L_ROLL = SIH_L_PITCH = l / sqrt(2) (half the distance between the left and right rotors of
an X with arm l), SIH_Q_MAX = cD_cL * Tmax (eq 5: yaw torque cD_cL per newton of thrust), and no drag
(quadgen's nominal plant has none: SIH_KDV = SIH_KDW = 0).
"""

from __future__ import annotations

import math

from quadgen.codegen.px4_module_params import param_for
from quadgen.deploy.px4_params import px4_values
from quadgen.model.params import Params

#: SIH's Euler step of the motor model diverges below about half its 2.5 ms step.
SIH_T_TAU_MIN = 0.002
#: PX4 SITL controller rate the generated code was built for (IMU_GYRO_RATEMAX, IMU_INTEG_RATE).
IMU_RATE_PARAMS = ("IMU_GYRO_RATEMAX", "IMU_INTEG_RATE")
#: SDLOG_PROFILE bits: 0 default set, 4 high rate (attitude, setpoint and actuator_motors unthrottled).
SDLOG_PROFILE_DEFAULT_AND_HIGH_RATE = 1 | 16
#: Altitude acceptance of the take-off (NAV_MC_ALT_RAD, m).
TAKEOFF_ALT_ACCEPT_M = 0.2
#: COM_OBL_RC_ACT value for Hold (AUTO_LOITER) after an Offboard link loss.
OFFBOARD_LOSS_HOLD = 5


class VehicleError(ValueError):
    """The quadgen parameters cannot be represented by PX4's SIH."""


def sih_vehicle(params: Params, motor_lag_s: float) -> dict[str, float]:
    """SIH_* parameters that make SIH's quadrotor quadgen's vehicle with motor time constant ``motor_lag_s``."""
    v = params.vehicle
    if v.quadratic_pwm:
        raise VehicleError("vehicle.quadratic_pwm = true: SIH's thrust is linear in the motor command; "
                           "fly a vehicle with the linear map (quadratic_pwm = false)")
    if not (math.isfinite(motor_lag_s) and motor_lag_s >= SIH_T_TAU_MIN):
        raise VehicleError(f"motor lag {motor_lag_s!r} s: SIH's motor model needs SIH_T_TAU >= {SIH_T_TAU_MIN} s")
    arm = v.l / math.sqrt(2.0)
    return {
        "SIH_MASS": v.m, "SIH_IXX": v.Ixx, "SIH_IYY": v.Iyy, "SIH_IZZ": v.Izz,
        "SIH_IXY": 0.0, "SIH_IXZ": 0.0, "SIH_IYZ": 0.0,
        "SIH_T_MAX": v.Tmax, "SIH_Q_MAX": v.cD_cL * v.Tmax,
        "SIH_L_ROLL": arm, "SIH_L_PITCH": arm,
        "SIH_KDV": 0.0, "SIH_KDW": 0.0,
        "SIH_T_TAU": float(motor_lag_s),
    }


def stock_allocation(params: Params) -> dict[str, float]:
    """PX4's own chain on the same airframe: control_allocator geometry (CA_ROTORi_*) and hover thrust.

    Rotors i = 0..3 in Quad-X order (front-right CCW, rear-left CCW, front-left CW, rear-right CW);
    KM > 0 for CCW as in PX4's airframe files; CT = Tmax so one unit of command is Tmax newtons.
    """
    v = params.vehicle
    arm = v.l / math.sqrt(2.0)
    out: dict[str, float] = {"CA_ROTOR_COUNT": 4}
    for i, (sx, sy, spin) in enumerate(((1, 1, 1), (-1, -1, 1), (1, -1, -1), (-1, 1, -1))):
        out[f"CA_ROTOR{i}_PX"] = sx * arm
        out[f"CA_ROTOR{i}_PY"] = sy * arm
        out[f"CA_ROTOR{i}_KM"] = spin * v.cD_cL
        out[f"CA_ROTOR{i}_CT"] = v.Tmax
    out["MPC_THR_HOVER"] = v.m * v.g / (4.0 * v.Tmax)
    return out


def run_params(params: Params, motor_lag_s: float, takeoff_alt_m: float, offboard_loss_s: float = 1.0,
               actor_enabled: bool | None = None) -> dict[str, float]:
    """Every parameter set in the boot pass of one run (saved in the working dir, then PX4 restarts).

    ``actor_enabled`` None: a stock run (no QG_* parameters); True/False: quadgen's QG_ACTOR_EN.
    """
    rate = params.controller.rate_hz
    if not (math.isfinite(takeoff_alt_m) and takeoff_alt_m > 0):
        raise VehicleError(f"take-off altitude must be positive, got {takeoff_alt_m!r}")
    out: dict[str, float] = {name: rate for name in IMU_RATE_PARAMS}
    out.update(sih_vehicle(params, motor_lag_s))
    out.update(stock_allocation(params))
    # NAV_MC_ALT_RAD: take-off counts as done within this of MIS_TAKEOFF_ALT, and Hold then stays at the
    # height reached (PX4's default 0.8 m would leave a 2 m take-off at 1.2 m).
    out.update({"SDLOG_PROFILE": SDLOG_PROFILE_DEFAULT_AND_HIGH_RATE, "MIS_TAKEOFF_ALT": takeoff_alt_m,
                "NAV_MC_ALT_RAD": TAKEOFF_ALT_ACCEPT_M,
                "COM_OF_LOSS_T": offboard_loss_s, "COM_OBL_RC_ACT": OFFBOARD_LOSS_HOLD})
    if actor_enabled is not None:
        out[param_for("actor_enabled").name] = 1 if actor_enabled else 0
        out.update(px4_values(params))      # the gains and controller constants of these parameters
    return out


def format_value(value: float) -> str:
    """A parameter value as ``param set`` takes it (integers without a decimal point)."""
    if float(value).is_integer() and abs(value) < 2**31:
        return str(int(value))
    return repr(float(value))
