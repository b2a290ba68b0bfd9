"""The part of quadgen's task that PX4 flies in Offboard, with velocity and acceleration feed-forward.

The paper's task (section 5; :class:`quadgen.sim.reference.trajectories.CircuitTrajectory`) is take-off ramp,
hover, circle, hover, landing ramp.  In the PX4 mission PX4 itself takes off (``commander takeoff``)
and lands (Land mode); Offboard streams the middle: first hover, the lap, second hover, i.e. the
trajectory from the end of the take-off ramp to the end of the second hover, shifted so that its first
point is where the vehicle hovers when Offboard starts (PX4 took it to the task's altitude).
``quadgen sitl`` flies the whole task; the circle metrics of both use this same window.

The derivatives are the trajectory's own, analytically: on the circle of radius R, angle
theta = 2 pi turns (t - t2) / circle_s, p = R (sin theta, 1 - cos theta), v = R w (cos, sin),
a = R w^2 (-sin, cos) with w = 2 pi turns / circle_s; the hovers have none.  At a corner (where the
velocity of the paper's task jumps) the value after the corner is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadgen.sim.reference.circuit_state import circuit_state as circuit_state
from quadgen.sim.reference.step_study import SquareSteps
from quadgen.sim.reference.trajectories import CircuitTrajectory


class ReferenceError(ValueError):
    """The trajectory has no take-off / circle / landing structure to take the Offboard part from."""


@dataclass(frozen=True)
class Setpoint:
    """One SET_POSITION_TARGET_LOCAL_NED: NED position, velocity, acceleration (m, m/s, m/s^2) and yaw."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    acceleration: tuple[float, float, float]
    yaw: float


def first_setpoint(arrays: tuple[np.ndarray, ...]) -> Setpoint:
    """The first row of a window's ``setpoints`` (positions, velocities, accelerations, yaw) as one
    Setpoint: what the mission streams."""
    p, v, a, yaw = arrays
    return Setpoint(tuple(map(float, p[0])), tuple(map(float, v[0])), tuple(map(float, a[0])), float(yaw[0]))


@dataclass(frozen=True)
class OffboardWindow:
    """Trajectory times [t_start, t_end] flown in Offboard, anchored at PX4's local position."""

    traj: CircuitTrajectory
    t_start: float
    t_end: float

    @classmethod
    def from_trajectory(cls, traj: object) -> OffboardWindow:
        if not isinstance(traj, CircuitTrajectory):
            raise ReferenceError(f"{traj!r}: the PX4 mission flies the hover-circle-hover part of a take-off/circle/"
                                 "landing trajectory (paper or helix), not a general trajectory")
        t1, _, _, t4, _ = traj.phase_times
        return cls(traj, t1, t4)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    @property
    def circle_span(self) -> tuple[float, float]:
        """Window times (from the start of the window) of the lap itself."""
        _, t2, t3, _, _ = self.traj.phase_times
        return t2 - self.t_start, t3 - self.t_start

    def parts(self, settle_s: float = 2.0) -> dict[str, tuple[float, float]]:
        """Named spans (window times) the attitude error is reported over, for SIH and sitl alike:
        the whole window, the first hover (before the corner into the circle; noise floor), the lap,
        and the lap from ``settle_s`` after its corner (the steady part of the turn)."""
        c0, c1 = self.circle_span
        return {"window": (0.0, self.duration), "hover": (0.0, c0), "lap": (c0, c1),
                "lap_settled": (min(c0 + settle_s, c1), c1)}

    def offset(self, anchor_ned: tuple[float, float, float]) -> np.ndarray:
        """Add to trajectory positions to get PX4 local positions: the window starts at ``anchor_ned``
        (where PX4's take-off left the vehicle hovering, at the task's altitude above home)."""
        p0 = self.traj.reference(np.array([self.t_start]))[0, :3]
        return np.asarray(anchor_ned, dtype=float) - p0

    def setpoints(self, s: np.ndarray | float, anchor_ned: tuple[float, float, float]) -> tuple[np.ndarray, ...]:
        """Positions (PX4 local NED), velocities, accelerations and yaw at window times ``s``."""
        ss = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.duration)
        t = self.t_start + ss
        pos, vel, acc = circuit_state(self.traj, t)
        yaw = self.traj.reference(t)[:, 3]
        return pos + self.offset(anchor_ned), vel, acc, yaw

    def setpoint(self, s: float, anchor_ned: tuple[float, float, float]) -> Setpoint:
        return first_setpoint(self.setpoints(s, anchor_ned))


@dataclass(frozen=True)
class StepWindow:
    """Position steps flown in Offboard: each corner (NED offset from where Offboard starts, m) is
    held ``hold_s``; position only (no feed-forward: a step has no finite derivative), yaw held at
    ``yaw``.  The 6 m square of the PX4 comparison is :meth:`square`.  The settled window of a
    step starts ``settle_s`` after its switch (docs/px4_sih.md, "Step missions")."""

    corners: tuple[tuple[float, float, float], ...]
    hold_s: float = 6.0
    settle_s: float = 3.0
    lead_s: float = 2.0                # hover at the start point before the first step
    yaw: float = 0.0
    yaws: tuple[float, ...] = ()       # a yaw per corner (rad); empty: ``yaw`` throughout

    @classmethod
    def square(cls, side_m: float = 6.0, hold_s: float = 6.0) -> StepWindow:
        xy = SquareSteps(side_m=float(side_m)).corners()     # the simulator's square, the same corners
        return cls(tuple((float(a), float(b), 0.0) for a, b in xy), hold_s)

    @property
    def duration(self) -> float:
        return self.lead_s + self.hold_s * len(self.corners)

    def switch_times(self) -> list[float]:
        """Window times of the steps."""
        return [self.lead_s + i * self.hold_s for i in range(len(self.corners))]

    def parts(self, settle_s: float | None = None) -> dict[str, tuple[float, float]]:
        """The whole window, the lead hover, and each step and its settled part."""
        settle = self.settle_s if settle_s is None else settle_s
        out = {"window": (0.0, self.duration), "hover": (0.0, self.lead_s)}
        for i, t in enumerate(self.switch_times()):
            out[f"step{i + 1}"] = (t, t + self.hold_s)
            out[f"step{i + 1}_settled"] = (t + settle, t + self.hold_s)
        return out

    def setpoints(self, s: np.ndarray | float, anchor_ned: tuple[float, float, float]) -> tuple[np.ndarray, ...]:
        ss = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.duration)
        k = np.floor((ss - self.lead_s) / self.hold_s).astype(int)
        offsets = np.vstack([np.zeros(3), np.asarray(self.corners, dtype=float)])
        idx = np.clip(k + 1, 0, len(self.corners))
        pos = np.asarray(anchor_ned, dtype=float) + offsets[idx]
        zeros = np.zeros_like(pos)
        yaw = np.asarray((self.yaw, *self.yaws), dtype=float)[idx] if self.yaws else np.full(ss.shape, self.yaw)
        return pos, zeros, zeros, yaw

    def setpoint(self, s: float, anchor_ned: tuple[float, float, float]) -> Setpoint:
        return first_setpoint(self.setpoints(s, anchor_ned))


@dataclass(frozen=True)
class FigureEightWindow:
    """A figure-eight (lemniscate of Gerono, x = A sin th, y = (A/2) sin 2th, NED offsets from where
    Offboard starts; with ``shape = "circle"`` a circle of radius A through the start) flown ``laps``
    times in ``period_s`` each, with the velocity and acceleration
    feed-forward of the curve itself; the phase rate ramps in and out smoothly over ``ramp_s`` so
    that the reference has no velocity or acceleration jump.  Derivatives by central differences of
    the (smooth) curve, step 1 ms."""

    amplitude_m: float = 3.0
    period_s: float = 8.0
    laps: int = 2
    ramp_s: float = 3.0
    lead_s: float = 2.0
    tail_s: float = 3.0
    yaw: float = 0.0
    shape: str = "eight"               # or "circle": x = A sin th, y = A (1 - cos th)

    @property
    def duration(self) -> float:
        return self.lead_s + self._curve_s + self.tail_s

    @property
    def _curve_s(self) -> float:
        # The ramps lose half their length in phase each: the laps take period * laps plus one ramp.
        return self.period_s * self.laps + self.ramp_s

    def _phase(self, s: np.ndarray) -> np.ndarray:
        """Phase th(s): the rate w = 2 pi / period times the smoothstep ramp S in, w, then S out, so
        th = w r I(t / r) in the ramp-in (I(u) = integral_0^u S = u^4 (5/2 - 3u + u^2), I(1) = 1/2),
        w r / 2 + w (t - r) on the plateau, and w (T - r) - w r I((T - t) / r) in the ramp-out: laps
        * 2 pi at the end (T = laps * period + r)."""
        w, r, big_t = 2.0 * np.pi / self.period_s, self.ramp_s, self._curve_s
        t = np.clip(s - self.lead_s, 0.0, big_t)

        def integ(u: np.ndarray) -> np.ndarray:
            u = np.clip(u, 0.0, 1.0)
            return u ** 4 * (2.5 + u * (-3.0 + u))
        return np.select([t <= r, t <= big_t - r],
                         [w * r * integ(t / r), w * r * 0.5 + w * (t - r)],
                         w * (big_t - r) - w * r * integ((big_t - t) / r))

    def _offset(self, s: np.ndarray) -> np.ndarray:
        th = self._phase(s)
        a = self.amplitude_m
        y = a * (1.0 - np.cos(th)) if self.shape == "circle" else 0.5 * a * np.sin(2.0 * th)
        return np.column_stack([a * np.sin(th), y, np.zeros_like(th)])

    def parts(self, settle_s: float = 2.0) -> dict[str, tuple[float, float]]:
        c0, c1 = self.lead_s, self.lead_s + self._curve_s
        return {"window": (0.0, self.duration), "hover": (0.0, c0), "lap": (c0, c1),
                "lap_settled": (min(c0 + self.ramp_s + settle_s, c1), c1 - self.ramp_s)}

    def setpoints(self, s: np.ndarray | float, anchor_ned: tuple[float, float, float]) -> tuple[np.ndarray, ...]:
        ss = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.duration)
        h = 1e-3
        p0, pp, pm = self._offset(ss), self._offset(ss + h), self._offset(ss - h)
        vel = (pp - pm) / (2 * h)
        acc = (pp - 2 * p0 + pm) / (h * h)
        return np.asarray(anchor_ned, dtype=float) + p0, vel, acc, np.full(ss.shape, self.yaw)

    def setpoint(self, s: float, anchor_ned: tuple[float, float, float]) -> Setpoint:
        return first_setpoint(self.setpoints(s, anchor_ned))


@dataclass(frozen=True)
class ChainWindow:
    """Windows flown one after the other in one Offboard phase: each starts where the one before
    ended (its last setpoint), e.g. the identification flight's steps, then its circle."""

    pieces: tuple[StepWindow | FigureEightWindow, ...]

    @property
    def duration(self) -> float:
        return sum(p.duration for p in self.pieces)

    def _starts(self) -> list[float]:
        return [sum(p.duration for p in self.pieces[:i]) for i in range(len(self.pieces))]

    def spans(self) -> list[tuple[float, float]]:
        return [(t, t + p.duration) for t, p in zip(self._starts(), self.pieces, strict=True)]

    def parts(self, settle_s: float = 2.0) -> dict[str, tuple[float, float]]:
        return {"window": (0.0, self.duration), "hover": (0.0, getattr(self.pieces[0], "lead_s", 0.0)),
                **{f"part{i + 1}": span for i, span in enumerate(self.spans())}}

    def setpoints(self, s: np.ndarray | float, anchor_ned: tuple[float, float, float]) -> tuple[np.ndarray, ...]:
        ss = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.duration)
        out = [np.zeros((ss.size, 3)), np.zeros((ss.size, 3)), np.zeros((ss.size, 3)), np.zeros(ss.size)]
        anchor = np.asarray(anchor_ned, dtype=float)
        for (a, b), part in zip(self.spans(), self.pieces, strict=True):
            m = (ss >= a) & ((ss < b) | (b == self.duration))
            if m.any():
                for arr, val in zip(out, part.setpoints(ss[m] - a, tuple(anchor)), strict=True):
                    arr[m] = val
            anchor = part.setpoints(part.duration, tuple(anchor))[0][0]     # the next part starts here
        return tuple(out)

    def setpoint(self, s: float, anchor_ned: tuple[float, float, float]) -> Setpoint:
        return first_setpoint(self.setpoints(s, anchor_ned))
