"""The motor: one first-order law for the four rotor thrusts (docs/spec.md section 3, eqs M1-M3).

Each motor's thrust T follows its command T_cmd with the time constant tau, the vehicle's
``motor_tau_s`` (s; 0 = no lag):

- eq (M1), continuous:  ``tau dT/dt = T_cmd - T``                                 (:func:`motor_rate`)
- eq (M2), the per-period factor of its exact zero-order-hold discretisation over dt (the command
  held over the period): ``lag = 1 - exp(-dt / tau)``, computed as ``-expm1(-dt / tau)``; ``lag = 1``
  (no lag: the thrust is the command) for tau = 0                                 (:func:`lag_factor`)
- eq (M3), discrete:    ``T_k+1 = T_k + lag (T_cmd,k - T_k)``                        (:func:`motor_step`)

These are quadgen's only motor-lag formulas.  The registry (quadgen/model/functions.py) holds them as
the named functions of :data:`MOTOR_FUNCTIONS` (``closed_loop_step`` applies eq M3), code generation
prints them into the NumPy and host C backends, and the simulator, the host C flight loop, the
linearisation and the identification evaluate them.  The factor of eq (M2) depends on tau and dt
only, so the simulator computes it once per vehicle and episode (:func:`motor_lag_factor`) and the
per-step law takes it as its input ``lag``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Final

import casadi as ca
import numpy as np

__all__ = ["MOTOR_FUNCTIONS", "MOTOR_TAU_MAX_S", "N_MOTORS", "functions", "lag_factor", "motor_lag_factor",
           "motor_rate", "motor_step", "rate_jacobians", "step_coefficients"]

#: Rotors of the Quad-X (layout of the thrust vectors: T1..T4, PX4 order).
N_MOTORS: Final[int] = 4
#: Largest motor time constant a vehicle may have (s): far above any real motor, a guard on typos.
MOTOR_TAU_MAX_S: Final[float] = 10.0
#: Names of the motor functions in the registry, in registry order.
MOTOR_FUNCTIONS: Final[tuple[str, ...]] = ("motor_rate", "motor_lag_factor", "motor_step")


def motor_rate(thrust: ca.SX, command: ca.SX, tau: ca.SX) -> ca.SX:
    """Eq (M1): dT/dt = (T_cmd - T) / tau of each motor (tau > 0)."""
    return (command - thrust) / tau


def lag_factor(tau: ca.SX, dt: ca.SX) -> ca.SX:
    """Eq (M2): the factor 1 - exp(-dt / tau) of the exact discretisation of eq (M1) over dt with the
    command held, as ``-expm1(-dt / tau)`` (no cancellation for tau >> dt); 1 for tau = 0."""
    return ca.if_else(tau > 0, -ca.expm1(-(dt / tau)), 1.0)


def motor_step(thrust: ca.SX, command: ca.SX, lag: ca.SX) -> ca.SX:
    """Eq (M3): the thrusts one period later, T + lag (T_cmd - T), with ``lag`` of eq (M2)."""
    return thrust + lag * (command - thrust)


@lru_cache(maxsize=1)
def functions() -> dict[str, ca.Function]:
    """The three laws as named ``casadi.Function`` (no vehicle constant: they never take P):
    ``motor_rate(T, T_cmd, motor_tau_s) -> T_dot``, ``motor_lag_factor(motor_tau_s, dt) -> lag`` and
    ``motor_step(T, T_cmd, lag) -> T_next`` (T, T_cmd, T_dot, T_next: the four motors)."""
    thrust, command = ca.SX.sym("T", N_MOTORS), ca.SX.sym("T_cmd", N_MOTORS)
    tau, dt, lag = ca.SX.sym("motor_tau_s"), ca.SX.sym("dt"), ca.SX.sym("lag")
    return {
        "motor_rate": ca.Function("motor_rate", [thrust, command, tau], [motor_rate(thrust, command, tau)],
                                  ["T", "T_cmd", "motor_tau_s"], ["T_dot"]),
        "motor_lag_factor": ca.Function("motor_lag_factor", [tau, dt], [lag_factor(tau, dt)],
                                        ["motor_tau_s", "dt"], ["lag"]),
        "motor_step": ca.Function("motor_step", [thrust, command, lag], [motor_step(thrust, command, lag)],
                                  ["T", "T_cmd", "lag"], ["T_next"]),
    }


def _check_tau(tau_s: np.ndarray | float) -> np.ndarray:
    tau = np.asarray(tau_s, dtype=float)
    if np.any(tau < 0) or not np.all(np.isfinite(tau)):
        raise ValueError(f"motor time constant must be finite and >= 0, got {tau_s!r}")
    return tau


def motor_lag_factor(dt: float, tau_s: np.ndarray | float) -> np.ndarray:
    """Eq (M2) evaluated (the registry's ``motor_lag_factor``): the factor of each time constant in
    ``tau_s`` (s, any shape; 0 = no lag, factor 1.0) over the period ``dt``; ValueError for a negative
    or non-finite tau or a period that is not positive."""
    tau = _check_tau(tau_s)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"motor lag period dt must be positive and finite, got {dt!r}")
    if tau.size == 0:
        return np.ones(tau.shape)
    out = functions()["motor_lag_factor"](ca.DM(tau.reshape(1, -1)), float(dt))
    return np.asarray(out, dtype=float).reshape(tau.shape)


@lru_cache(maxsize=1)
def _jacobians() -> tuple[ca.Function, ca.Function]:
    f = functions()
    thrust, command = ca.SX.sym("T", N_MOTORS), ca.SX.sym("T_cmd", N_MOTORS)
    tau, lag = ca.SX.sym("motor_tau_s"), ca.SX.sym("lag")
    rate = f["motor_rate"](thrust, command, tau)
    step = f["motor_step"](thrust, command, lag)
    # The laws are linear in (T, T_cmd): their Jacobians hold no T or T_cmd.
    rate_jac = ca.Function("motor_rate_jacobians", [tau], [ca.densify(ca.jacobian(rate, thrust)),
                                                           ca.densify(ca.jacobian(rate, command))])
    step_jac = ca.Function("motor_step_jacobians", [lag], [ca.densify(ca.jacobian(step, thrust)),
                                                           ca.densify(ca.jacobian(step, command))])
    return rate_jac, step_jac


def rate_jacobians(tau_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(dT_dot/dT, dT_dot/dT_cmd) of eq (M1) at time constant ``tau_s`` > 0: the motor block of a
    continuous state-space model (4 x 4 each, -I/tau and I/tau)."""
    tau = float(_check_tau(tau_s))
    if not tau > 0:
        raise ValueError("the continuous motor law needs a time constant > 0 (tau = 0 has no motor state)")
    a, b = _jacobians()[0](tau)
    return np.asarray(a, dtype=float), np.asarray(b, dtype=float)


def step_coefficients(lag: float) -> tuple[float, float]:
    """(dT_next/dT, dT_next/dT_cmd) of eq (M3) for one motor at factor ``lag``: the law as the linear
    recursion T_k+1 = a T_k + b T_cmd,k (a = 1 - lag, b = lag)."""
    a, b = _jacobians()[1](float(lag))
    return float(np.asarray(a)[0, 0]), float(np.asarray(b)[0, 0])
