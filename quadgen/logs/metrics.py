"""The paper's metrics on a flight log: ||e_eta|| against the logged attitude reference, eq (26) at
the agent rate, position tracking error, motor saturation share.

Attitude (tables 6-7 of the paper, docs/spec.md section 5): e_eta = eta_r - eta with the yaw error wrapped to
(-pi, pi], both in ZYX Euler angles of the logged quaternions (:mod:`quadgen.sim.engine.attitude`).  The
estimate is interpolated and the reference held (sample-and-hold, as the controller sees it) at
the agent steps: every ``agent.period_s`` (0.05 s, 20 Hz) of each airborne segment.  RMSE, maximum,
eq (26) bin counts and reward come from :mod:`quadgen.sim.scoring.metrics` and the model registry's
``reward`` function (one definition of eq 26).  An agent step without a valid estimate or reference
(a gap in the log, a reference not published for ``MAX_SETPOINT_AGE_S``) is left out and counted.

Position: ||p_r - p|| at the same steps, over the steps where the reference sets all three axes
(trajectory_setpoint marks an axis it does not control with NaN: velocity-only take-off, landing).

Motors: the share of the airborne actuator_motors samples in which some motor command is at a limit
(at most ``SAT_EPS`` above 0 or below 1), and per limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from quadgen.logs import signals
from quadgen.logs.errors import LogError
from quadgen.logs.reader import FlightLogFile
from quadgen.logs.resample import hold, interp_linear, interp_quaternions
from quadgen.logs.segments import Segment, mask_of, total_s
from quadgen.model import build
from quadgen.model.params import Params
from quadgen.sim.engine.attitude import quat_to_euler_zyx
from quadgen.sim.reference.angles import wrap
from quadgen.sim.scoring.metrics import FlightMetrics

__all__ = [
    "AgentGrid",
    "MAX_GAP_S",
    "MAX_SETPOINT_AGE_S",
    "SAT_EPS",
    "agent_grid",
    "attitude_errors",
    "attitude_metrics",
    "motor_saturation",
    "position_errors",
    "position_metrics",
]

#: Longest gap between two estimate samples that is interpolated across (s).
MAX_GAP_S = 0.5
#: Oldest reference sample that still counts as the current reference (s).
MAX_SETPOINT_AGE_S = 0.5
#: A motor command within this of 0 or 1 is at its limit.
SAT_EPS = 1e-3


def _wrap(a: np.ndarray) -> np.ndarray:
    """The registry's angle wrap (quadgen/sim/reference/angles.py)."""
    return wrap(a)


@dataclass(frozen=True)
class AgentGrid:
    """Agent-step times (s since the log's start) over the segments, and each step's segment index."""

    t: np.ndarray
    segment: np.ndarray
    period_s: float


def agent_grid(segments: list[Segment], period_s: float) -> AgentGrid:
    """Every ``period_s`` from the start of each segment to its end (the agent steps of eq 26)."""
    ts, idx = [], []
    for i, s in enumerate(segments):
        n = int(np.floor(s.duration / period_s + 1e-9)) + 1
        ts.append(s.start + np.arange(n) * period_s)
        idx.append(np.full(n, i))
    if not ts:
        return AgentGrid(np.zeros(0), np.zeros(0, dtype=int), period_s)
    return AgentGrid(np.concatenate(ts), np.concatenate(idx), period_s)


def attitude_errors(log: FlightLogFile, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, str]]:
    """(e_eta (n, 3), eta (n, 3)) at times ``t``; NaN rows where the log has no valid sample."""
    att = signals.attitude(log)
    ref = signals.attitude_setpoint(log)
    eta = quat_to_euler_zyx(interp_quaternions(att.t, att.values, t, MAX_GAP_S))
    eta_r = hold(ref.t, ref.values, t, MAX_SETPOINT_AGE_S)
    e = eta_r - eta
    e[:, 2] = _wrap(e[:, 2])
    return e, eta, {"estimate": att.source, "reference": ref.source}


def _reward_steps(err: np.ndarray, params: Params) -> np.ndarray:
    """Eq (26) reward of each step through the model registry's ``reward`` function."""
    if err.size == 0:
        return np.zeros(0)
    fn = build(params)["reward"].map(int(err.size))
    return np.asarray(fn(err.reshape(1, -1)), dtype=float).reshape(-1)


def attitude_metrics(log: FlightLogFile, grid: AgentGrid, params: Params) -> dict[str, Any]:
    """RMSE, max and mean of ||e_eta|| (rad), eq (26) bins and reward over the valid agent steps."""
    e, _, sources = attitude_errors(log, grid.t)
    norm = np.linalg.norm(e, axis=1)
    ok = np.isfinite(norm)
    if not np.any(ok):
        raise LogError(f"{log.path}: no agent step in the airborne segments has both an attitude estimate and "
                       f"a reference younger than {MAX_SETPOINT_AGE_S} s")
    m = FlightMetrics.from_errors(norm[ok])
    rewards = _reward_steps(norm[ok], params)
    i_max = int(np.nanargmax(np.where(ok, norm, -np.inf)))
    out = m.to_dict()
    out.update(
        reward_sum=float(rewards.sum()),
        reward_per_step=float(rewards.mean()),
        t_max_s=float(grid.t[i_max]),
        rmse_axes=[float(np.sqrt(np.mean(e[ok, j] ** 2))) for j in range(3)],
        agent_period_s=grid.period_s,
        steps_total=int(norm.size),
        steps_left_out=int(np.count_nonzero(~ok)),
        sources=sources,
    )
    return out


def position_errors(log: FlightLogFile, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """(p (n, 3), p_r (n, 3), psi_r (n,), reference source) at times ``t``; NaN where not valid."""
    pos = signals.local_position(log)
    ref = signals.position_setpoint(log)
    p = interp_linear(pos.t, pos.values[:, 0:3], t, MAX_GAP_S)
    r = hold(ref.t, ref.values, t, MAX_SETPOINT_AGE_S)
    return p, r[:, 0:3], r[:, 3], ref.source


def position_metrics(log: FlightLogFile, grid: AgentGrid) -> dict[str, Any]:
    """RMSE and max of ||p_r - p|| (m) over the agent steps with a full position reference."""
    p, r, _, source = position_errors(log, grid.t)
    e = r - p
    full = np.all(np.isfinite(e), axis=1)
    if not np.any(full):
        raise LogError(f"{log.path}: no agent step in the airborne segments has a position reference on all "
                       f"three axes ({source} sets none, or only velocities)")
    norm = np.linalg.norm(e[full], axis=1)
    horiz = np.linalg.norm(e[full, 0:2], axis=1)
    i_max = int(np.argmax(norm))
    return {
        "rmse_m": float(np.sqrt(np.mean(norm**2))),
        "max_m": float(norm.max()),
        "t_max_s": float(grid.t[full][i_max]),
        "rmse_horizontal_m": float(np.sqrt(np.mean(horiz**2))),
        "rmse_vertical_m": float(np.sqrt(np.mean(e[full, 2] ** 2))),
        "steps": int(np.count_nonzero(full)),
        "steps_without_full_reference": int(np.count_nonzero(~full)),
        "reference": source,
    }


def motor_saturation(log: FlightLogFile, segments: list[Segment]) -> dict[str, Any]:
    """Share of airborne actuator_motors samples with a motor at a limit (any, upper 1, lower 0)."""
    mot = signals.motors(log)
    inside = mask_of(segments, mot.t)
    u = mot.values[inside]
    if u.shape[0] == 0:
        raise LogError(f"{log.path}: actuator_motors has no sample in the airborne segments")
    finite = np.isfinite(u)
    count = finite.sum(axis=0)
    mean = np.where(count > 0, np.where(finite, u, 0.0).sum(axis=0) / np.maximum(count, 1), np.nan)  # NaN: no sample
    upper = finite & (u >= 1.0 - SAT_EPS)
    lower = finite & (u <= SAT_EPS)
    return {
        "share_any": float(np.mean(np.any(upper | lower, axis=1))),
        "share_upper": float(np.mean(np.any(upper, axis=1))),
        "share_lower": float(np.mean(np.any(lower, axis=1))),
        "share_upper_per_motor": [float(v) for v in np.mean(upper, axis=0)],
        "share_lower_per_motor": [float(v) for v in np.mean(lower, axis=0)],
        "mean_command": [float(v) for v in mean],
        "motors": int(u.shape[1]),
        "samples": int(u.shape[0]),
        "rate_hz": float(u.shape[0] / max(total_s(segments), 1e-9)),
        "source": mot.source,
    }
