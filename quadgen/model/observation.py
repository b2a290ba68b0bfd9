"""The agent's observation S, written once (docs/observation.md); every backend and the autopilot call it.

Three kinds, each 12 elements (layout.OBSERVATIONS names them):

- ``paper``: S = [p, eta, e_p, e_eta] (the paper's section 4.1): measured NED position and Euler
  angles, position error r_p - p, attitude error e_eta.  The absolute position and heading tie the
  agent to the trajectory it was trained on.
- ``tracking``: S = [R_psi^T e_p, e_eta, R_psi^T v, omega]: the position error and the velocity in the
  heading frame (the NED frame turned by the measured yaw psi about the vertical), the attitude
  error and the body rates.  No absolute position or heading: the same flight shifted anywhere or
  turned to any heading gives the same observation, so what the agent learns on one path holds on
  another (a circle with the yaw following the path looks like a straight line in the heading frame).
- ``history``: S = [R_psi^T e_p, e_eta, R_psi^T v, m]: the tracking kind with the body rates replaced
  by a memory of the recent flight, m, the attitude error's exponential average over the last
  MEMORY_TAU_S (:func:`observation_memory`, carried from one agent step to the next): a change that
  lasts (a weak motor's steady error) shows in m, a gust passes through it.  ``observation_history``
  gives the memory's input, e_eta, in m's place; :func:`observation_memory` puts m there.

Rules shared by every kind (the controller's, model/envelope.py):

- a measured value that is not finite or beyond its envelope bound (or a reference position or yaw
  that is infinite or beyond its bound) is replaced by 0 and clears the
  second output ``valid`` (1 where every measured value is valid): the autopilot does not run the
  actor on such an observation (its bad-input fallback to the manual gains).  The model has no
  non-finite constants, so the flag, not a NaN, carries it;
- a NaN reference position ("not controlled", PX4 trajectory_setpoint) gives a zero position error
  on that axis;
- ``first`` = 1 before the controller's first step, when the attitude error it reports does not
  exist yet: e_eta = [0, 0, wrap(psi_r - psi)] (a NaN yaw reference, "hold", gives 0).
"""

from __future__ import annotations

import math
from typing import Final

import casadi as ca

from quadgen.model import envelope, layout
from quadgen.model.kinematics import wrap_angle

#: Observation kinds: name -> what each element is (layout order).
KINDS: Final[tuple[str, ...]] = tuple(layout.OBSERVATIONS)
#: The kind of the paper (the default of a training config).
PAPER: Final[str] = "paper"


def _valid(v: ca.SX, bound: float) -> ca.SX:
    """1 where v is finite and |v| <= bound, else 0 (NaN fails every comparison)."""
    return ca.fabs(v) <= bound


def _checked(v: ca.SX, bound: float) -> ca.SX:
    """v where valid, else 0 (a select: a NaN in v never leaks)."""
    return ca.if_else(_valid(v, bound), v, 0.0)


def _position_error(ref_i: ca.SX, p_i: ca.SX) -> ca.SX:
    """r_p - p on one axis (p already checked); 0 where the reference is NaN (not controlled)."""
    return ca.if_else(_valid(ref_i, envelope.REF_BOUND[0]), ref_i - p_i, 0.0)


def attitude_error(x_meas: ca.SX, ref: ca.SX, e_eta: ca.SX, first: ca.SX) -> ca.SX:
    """The controller's e_eta, or before its first step [0, 0, wrap(psi_r - psi)]."""
    psi = _checked(x_meas[8], envelope.STATE_BOUND[8])
    e_psi0 = ca.if_else(_valid(ref[3], envelope.REF_BOUND[3]), wrap_angle(ref[3] - psi), 0.0)
    start = ca.vertcat(0.0, 0.0, e_psi0)
    e_ok = ca.vertcat(*[_checked(e_eta[i], envelope.ANGLE_MAX_RAD) for i in range(3)])
    return ca.if_else(first > 0.5, start, e_ok)


def observation_valid(x_meas: ca.SX, ref: ca.SX, e_eta: ca.SX, first: ca.SX) -> ca.SX:
    """1 where every measured state element (and, after the first step, the attitude error) is valid
    and no position or yaw reference is beyond its bound (a NaN one is "not controlled", not bad;
    an infinite or huge one is bad, as in the controller)."""
    ok = ca.SX(1.0)
    for i in range(layout.N_REF_POSE):
        ok = ca.logic_and(ok, 1 - (ca.fabs(ref[i]) > envelope.REF_BOUND[i]))  # NaN compares false
    for i in range(layout.N_STATE):
        ok = ca.logic_and(ok, _valid(x_meas[i], envelope.STATE_BOUND[i]))
    for i in range(3):
        ok = ca.logic_and(ok, ca.logic_or(first > 0.5, _valid(e_eta[i], envelope.ANGLE_MAX_RAD)))
    return ca.if_else(ok, 1.0, 0.0)


def observation(kind: str, x_meas: ca.SX, ref: ca.SX, e_eta: ca.SX, first: ca.SX) -> ca.SX:
    """S of ``kind`` (module docstring) from the measured state, the reference (layout.REF), the
    controller's attitude error and the first-step flag (invalid measured values read 0; see
    :func:`observation_valid`)."""
    if kind not in layout.OBSERVATIONS:
        raise KeyError(f"unknown observation kind {kind!r}; known: {', '.join(layout.OBSERVATIONS)}")
    meas = [_checked(x_meas[i], envelope.STATE_BOUND[i]) for i in range(layout.N_STATE)]
    e_p = [_position_error(ref[i], meas[i]) for i in range(3)]
    e_att = attitude_error(x_meas, ref, e_eta, first)
    if kind == "paper":
        return ca.vertcat(*meas[0:3], *meas[6:9], *e_p, e_att)
    c, s = ca.cos(meas[8]), ca.sin(meas[8])
    e_h = [c * e_p[0] + s * e_p[1], -s * e_p[0] + c * e_p[1], e_p[2]]
    v_h = [c * meas[3] + s * meas[4], -s * meas[3] + c * meas[4], meas[5]]
    if kind in layout.MEMORY_KINDS:       # the memory's input in its place (observation_memory)
        return ca.vertcat(*e_h, e_att, *v_h, e_att)
    return ca.vertcat(*e_h, e_att, *v_h, *meas[9:12])


#: The memory's time constant (s): the attitude error's average over about the last two seconds.
MEMORY_TAU_S: Final[float] = 2.0


def memory_weight(period_s: float) -> float:
    """The weight of each new agent step's input in the memory, 1 - exp(-Ts / MEMORY_TAU_S)."""
    return 1.0 - math.exp(-period_s / MEMORY_TAU_S)


def observation_memory(memory: ca.SX, obs: ca.SX, valid: ca.SX, first: ca.SX, period_s: float) -> dict[str, ca.SX]:
    """One agent step of the memory of a kind of layout.MEMORY_KINDS: its input e (the last N_MEMORY
    elements of ``obs``, what ``observation_<kind>`` puts there), m_next = m + w (e - m) with
    w = :func:`memory_weight`; m_next = e on the first step (``first`` = 1, no memory yet); the memory
    held where the observation is not ``valid``.  ``obs_out`` is ``obs`` with m_next in their place:
    what the actor sees."""
    k = layout.N_OBS - layout.N_MEMORY
    w = memory_weight(period_s)
    e = obs[k:]
    m_next = ca.if_else(first > 0.5, e, ca.if_else(valid > 0.5, memory + w * (e - memory), memory))
    return {"obs_out": ca.vertcat(obs[:k], m_next), "memory_next": m_next}
