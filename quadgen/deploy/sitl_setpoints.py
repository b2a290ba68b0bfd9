"""The trajectory_setpoint stream that PX4 receives in Offboard, for ``quadgen sitl``.

What the PX4 harness streams (:mod:`quadgen.px4.mission`): SET_POSITION_TARGET_LOCAL_NED with
position, velocity and acceleration (NED) and yaw, the fields its feed-forward choice leaves out
ignored by the message's ``type_mask`` (:data:`quadgen.deploy.offboard.TYPE_MASKS`: ``full``,
``velocity`` or ``none``; the yaw rate is never sent).  PX4's MAVLink receiver turns every ignored
field into NaN in trajectory_setpoint, and the module's flight-mode unit reads NaN as "not set"
(``quadgen_modes.h``).  The derivatives are the ones the harness sends: for a take-off / circle /
landing trajectory (paper, helix) the trajectory's own, analytically, right-hand at the corners
(:func:`quadgen.sim.reference.circuit_state.circuit_state`); for any other trajectory (a CSV) the central
differences of :meth:`quadgen.sim.reference.trajectory_base.Trajectory.reference_table` on the stream's times.

A stream is a list of setpoints, each with the time (us from the first controller step) at which
PX4 receives it; the module flies the latest one received (:meth:`SetpointStream.latest`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadgen.deploy.offboard import TYPE_MASKS
from quadgen.model import layout
from quadgen.sim.reference.circuit_state import circuit_state
from quadgen.sim.reference.trajectories import CircuitTrajectory

#: The feed-forward choices, named as the harness names them (MissionConfig.feedforward).
FEEDFORWARD: tuple[str, ...] = tuple(TYPE_MASKS)
#: One setpoint: trajectory_setpoint's fields in this order (the shim's ``sp``,
#: templates/c/host/quadgen_modes_shim.c.j2), with the type_mask bits that ignore each.
FIELDS: tuple[tuple[str, int, tuple[int, ...]], ...] = (
    ("position", 3, (0, 1, 2)), ("velocity", 3, (3, 4, 5)), ("acceleration", 3, (6, 7, 8)),
    ("yaw", 1, (10,)), ("yawspeed", 1, (11,)),
)
N_SP = sum(size for _, size, _ in FIELDS)


def _slices() -> dict[str, slice]:
    out, i = {}, 0
    for name, size, _ in FIELDS:
        out[name] = slice(i, i + size)
        i += size
    return out


#: Column slice of each field in a setpoint row.
SLICES: dict[str, slice] = _slices()


def feedforward_name(feedforward: bool | str) -> str:
    """The harness's name of a feed-forward choice: ``True`` is ``full`` (velocity and acceleration),
    ``False`` is ``none`` (position and yaw only, the paper's reference); a name passes if known."""
    if isinstance(feedforward, bool):
        return "full" if feedforward else "none"
    if feedforward not in TYPE_MASKS:
        raise ValueError(f"feed-forward {feedforward!r}: one of {', '.join(FEEDFORWARD)}")
    return str(feedforward)


def ignored_columns(feedforward: bool | str) -> np.ndarray:
    """(N_SP,) bool: the columns that the feed-forward choice's type_mask ignores (NaN in PX4)."""
    mask = TYPE_MASKS[feedforward_name(feedforward)]
    cols = np.zeros(N_SP, dtype=bool)
    for name, _, bits in FIELDS:
        cols[SLICES[name]] = [bool(mask >> b & 1) for b in bits]
    return cols


def setpoints(traj: Any, t: np.ndarray, feedforward: bool | str) -> np.ndarray:
    """(n, N_SP) setpoints of ``traj`` at times ``t`` (s, evenly spaced) as PX4 receives them."""
    t = np.asarray(t, dtype=float)
    table = np.asarray(traj.reference_table(t, feedforward=True), dtype=float)   # (n, N_REF)
    out = np.empty((t.size, N_SP))
    out[:, SLICES["position"]] = table[:, [layout.REF.index(k) for k in ("x_r", "y_r", "z_r")]]
    out[:, SLICES["yaw"]] = table[:, [layout.REF.index("psi_r")]]
    if isinstance(traj, CircuitTrajectory):
        _, vel, acc = circuit_state(traj, t)
    else:
        vel = table[:, [layout.REF.index(k) for k in ("vx_r", "vy_r", "vz_r")]]
        acc = table[:, [layout.REF.index(k) for k in ("ax_r", "ay_r", "az_r")]]
    out[:, SLICES["velocity"]], out[:, SLICES["acceleration"]] = vel, acc
    out[:, SLICES["yawspeed"]] = np.nan
    out[:, ignored_columns(feedforward)] = np.nan
    return out


@dataclass(frozen=True)
class SetpointStream:
    """Setpoints in the order PX4 receives them: ``t_us`` (n,) int64, non-decreasing (us from the first
    controller step), ``sp`` (n, N_SP) (:data:`FIELDS`; NaN: not set)."""

    t_us: np.ndarray
    sp: np.ndarray

    def __post_init__(self) -> None:
        t, sp = np.asarray(self.t_us), np.asarray(self.sp)
        if t.ndim != 1 or sp.shape != (t.size, N_SP):
            raise ValueError(f"a setpoint stream has times (n,) and setpoints (n, {N_SP}), got {t.shape} and "
                             f"{sp.shape}")
        if t.size and (np.any(np.diff(t) < 0) or t[0] < 0):
            raise ValueError("setpoint times must be non-negative and in order")

    def latest(self, now_us: np.ndarray) -> np.ndarray:
        """Index of the latest setpoint received at or before each time of ``now_us`` (-1: none yet)."""
        return np.searchsorted(self.t_us, now_us, side="right") - 1


def step_times_us(n: int, dt: float) -> np.ndarray:
    """PX4 time (us) of controller steps 0 .. n-1 at period ``dt`` (s)."""
    return np.rint(np.arange(n) * dt * 1e6).astype(np.int64)


def offboard_stream(traj: Any, n_steps: int, dt: float, feedforward: bool | str,
                    rate_hz: float | None = None) -> SetpointStream:
    """The stream of ``traj`` for ``n_steps`` controller steps of ``dt``: with ``rate_hz`` None one
    fresh setpoint at every controller step (the trajectory at the step's time), else setpoints at
    ``rate_hz`` (the harness streams 60 Hz, MissionConfig.stream_hz) that the controller holds in between."""
    if rate_hz is None:
        t = np.arange(n_steps) * dt
        return SetpointStream(step_times_us(n_steps, dt), setpoints(traj, t, feedforward))
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"setpoint rate {rate_hz!r} Hz: a positive number")
    n = int(math.floor((n_steps - 1) * dt * rate_hz + 1e-9)) + 1
    t = np.arange(n) / rate_hz
    return SetpointStream(np.rint(t * 1e6).astype(np.int64), setpoints(traj, t, feedforward))
