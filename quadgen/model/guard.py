"""Run-time guard of the deployed agent (docs/guard.md): the agent's action fades to the manual gains
(n -> 0, eq 22 gives k = k0) when the agent flies outside what it was trained on or the loop it tunes
is visibly failing, and fades back in when both are over.

One agent step (Ts) of the guard, for one vehicle:

- ``u`` is the observation in envelope coordinates, u_i = (S_i - c_i) / h_i with the centre c and
  half-width h of the training envelope (the range of S seen in the agent's training flights,
  widened by a margin; quadgen/deploy/envelope.py).  Outside the envelope: max |u_i| > 1.
- ``err`` is ||e_eta|| at this agent step and ``sat`` the share of its controller steps the mixer
  had to desaturate.  Their exponentially weighted means over ``ENERGY_TAU_S`` are the loop-health
  signals: mean ||e_eta||^2 above ``ERR_TRIP_RAD``^2 (20 degrees RMS: attitude tracking has failed)
  or a mean saturation share above ``SAT_TRIP`` (the motors are out of authority half the time).
- The weight w in [0, 1] multiplies the action: it decays with ``FADE_OUT_TAU_S`` while any signal
  trips, and recovers with ``FADE_IN_TAU_S`` otherwise (smooth in both directions, no switching
  transient on the gains).  A non-finite input counts as a trip; the state restarts if corrupted.

Outputs: the action applied n_eff = w n, the next guard state [mean err^2, mean sat, w], and 1.0
where the guard is engaged (w below 1 - 1e-3 or tripped this step).
"""

from __future__ import annotations

import math
from typing import Final

import casadi as ca

from quadgen.model.dynamics import is_finite

ERR_TRIP_RAD: Final[float] = 0.35
SAT_TRIP: Final[float] = 0.5
ENERGY_TAU_S: Final[float] = 1.0
FADE_OUT_TAU_S: Final[float] = 0.25
FADE_IN_TAU_S: Final[float] = 3.0
#: Guard state at rest: no error, no saturation, the agent fully in.
GUARD_STATE_INIT: Final[tuple[float, ...]] = (0.0, 0.0, 1.0)


_finite = is_finite  # the model's finiteness rule (|v| < FINITE_BOUND)


def agent_guard(u: ca.SX, err: ca.SX, sat: ca.SX, state: ca.SX, n: ca.SX, ts: float) -> dict[str, ca.SX]:
    """One guard step at the agent period ``ts`` (s); see the module docstring."""
    a_e = 1.0 - math.exp(-ts / ENERGY_TAU_S)
    k_out = math.exp(-ts / FADE_OUT_TAU_S)
    k_in = math.exp(-ts / FADE_IN_TAU_S)
    energy, sat_mean, w = state[0], state[1], state[2]
    state_ok = ca.logic_and(ca.logic_and(_finite(energy), _finite(sat_mean)),
                            ca.logic_and(w >= 0.0, w <= 1.0))
    energy = ca.if_else(state_ok, energy, 0.0)
    sat_mean = ca.if_else(state_ok, sat_mean, 0.0)
    w = ca.if_else(state_ok, w, 0.0)  # a corrupted state restarts from the manual gains
    inputs_ok = ca.logic_and(_finite(err), _finite(sat))
    e2 = ca.if_else(inputs_ok, err * err, 0.0)
    s_in = ca.if_else(inputs_ok, ca.fmin(ca.fmax(sat, 0.0), 1.0), 0.0)
    energy_next = energy + a_e * (e2 - energy)
    sat_next = sat_mean + a_e * (s_in - sat_mean)
    u_max = ca.SX(0.0)
    u_ok = ca.SX(1.0)
    for ui in ca.vertsplit(u):
        u_ok = ca.logic_and(u_ok, _finite(ui))
        u_max = ca.fmax(u_max, ca.if_else(_finite(ui), ca.fabs(ui), 0.0))
    outside = ca.logic_or(u_max > 1.0, 1 - u_ok)
    failing = ca.logic_or(energy_next > ERR_TRIP_RAD**2, sat_next > SAT_TRIP)
    trip = ca.logic_or(ca.logic_or(outside, failing), 1 - inputs_ok)
    w_next = ca.if_else(trip, k_out * w, 1.0 - k_in * (1.0 - w))
    n_ok = [ca.if_else(_finite(ni), ni, 0.0) for ni in ca.vertsplit(n)]
    n_eff = ca.vertcat(*[w_next * ni for ni in n_ok])
    engaged = ca.if_else(ca.logic_or(trip, w_next < 1.0 - 1e-3), 1.0, 0.0)
    return {"n_eff": n_eff, "state_next": ca.vertcat(energy_next, sat_next, w_next), "engaged": engaged}
