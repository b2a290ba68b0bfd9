"""The square of position steps in quadgen's simulator: the reference and the per-step figures
(time to within 0.3 m for good, overshoot along the step), the simulator's side of the PX4
comparison's square (quadgen/px4/reference.py ``StepWindow``; docs/controller.md)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadgen.sim.reference.trajectories import CsvTrajectory

#: A step is reached when the vehicle is this close to the corner for good.
STEP_RADIUS_M = 0.3


@dataclass(frozen=True)
class SquareSteps:
    """Take-off ramp to ``alt_m`` over ``takeoff_s``, a hover until ``lead_s``, then the four corners of
    a ``side_m`` square (NED, x first), each held ``hold_s``."""

    side_m: float = 6.0
    hold_s: float = 6.0
    alt_m: float = 2.0
    takeoff_s: float = 5.0
    lead_s: float = 8.0

    def corners(self) -> np.ndarray:
        s = self.side_m
        return np.array([[s, 0.0], [s, s], [0.0, s], [0.0, 0.0]])

    def switch_times(self) -> list[float]:
        return [self.lead_s + k * self.hold_s for k in range(len(self.corners()))]

    def trajectory(self) -> CsvTrajectory:
        t = np.arange(0.0, self.lead_s + 4 * self.hold_s + 0.001, 0.01)
        k = np.clip(np.floor((t - self.lead_s) / self.hold_s).astype(int), -1, 3)
        xy = np.where((k >= 0)[:, None], self.corners()[np.maximum(k, 0)], 0.0)
        z = -self.alt_m * np.clip(t / self.takeoff_s, 0.0, 1.0)
        return CsvTrajectory(t, np.column_stack([xy, z, np.zeros_like(t)]), "square")

    def figures(self, t: np.ndarray, x: np.ndarray, r: np.ndarray) -> list[dict[str, float | None]]:
        """Per step of a flight (t, true states x (T, 12), references r (T, >= 3)): the time from the
        switch until within STEP_RADIUS_M for good (None: not by the next switch) and the largest
        distance beyond the corner along the step (0 if never passed)."""
        out = []
        prev = np.zeros(2)
        for ts, corner in zip(self.switch_times(), self.corners(), strict=True):
            sel = (t >= ts) & (t < ts + self.hold_s)
            e = np.linalg.norm(x[sel, :3] - r[sel, :3], axis=1)
            outside = np.nonzero(e >= STEP_RADIUS_M)[0]
            if outside.size == 0:
                t03: float | None = 0.0
            else:
                t03 = None if outside[-1] == e.size - 1 else float(t[sel][outside[-1] + 1] - ts)
            u = (corner - prev) / np.linalg.norm(corner - prev)
            over = float(max(0.0, np.max((x[sel, :2] - corner) @ u)))
            out.append({"time_to_0p3m_s": t03, "overshoot_m": over})
            prev = corner
        return out


def tilt_deg(x: np.ndarray) -> np.ndarray:
    """Tilt of the body z axis from the vertical (deg) of states x (..., 12)."""
    return np.degrees(np.arccos(np.clip(np.cos(x[..., 6]) * np.cos(x[..., 7]), -1.0, 1.0)))
