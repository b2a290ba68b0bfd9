"""What every reference trajectory is (:class:`Trajectory`: position (NED) and yaw as functions of
time, docs/spec.md section 1) and the error a bad one raises.  The trajectories themselves are in
:mod:`quadgen.sim.reference.trajectories` and :mod:`quadgen.sim.reference.trajectory_families`.
"""

from __future__ import annotations

import abc
from typing import Any

import numpy as np

from quadgen.model import layout

__all__ = ["Trajectory", "TrajectoryError", "as_times"]


class TrajectoryError(ValueError):
    """A trajectory definition is invalid.  ``line`` is the 1-based line of a CSV file (or None)."""

    def __init__(self, message: str, line: int | None = None, path: str | None = None) -> None:
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        elif line is not None:
            where = f"line {line}: "
        super().__init__(where + message)
        self.line = line
        self.path = path


def as_times(t: Any) -> np.ndarray:
    """Times as a finite 1-D float array (a scalar becomes one sample)."""
    arr = np.asarray(t, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise TrajectoryError(f"times must be a scalar or a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise TrajectoryError("times must be finite")
    return arr


class Trajectory(abc.ABC):
    """A reference trajectory: ``reference(t) -> (len(t), 4)`` = [x_r, y_r, z_r, psi_r] (NED, rad)."""

    @property
    @abc.abstractmethod
    def duration(self) -> float:
        """Length of the flight (s); the reference is held at its end values after it."""

    @abc.abstractmethod
    def reference(self, t: np.ndarray) -> np.ndarray:
        """Reference at times ``t`` (s), shape ``(len(t), 4)``."""

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Times ``0, dt, ..., duration`` (rounded to whole steps) and the reference there."""
        if not dt > 0:
            raise TrajectoryError(f"sample period must be positive, got {dt!r}")
        n = int(round(self.duration / dt))
        t = np.arange(n + 1) * dt
        return t, self.reference(t)

    def reference_table(self, t: np.ndarray, feedforward: bool = False) -> np.ndarray:
        """The controller's full reference (layout.REF) at the evenly spaced times ``t``.

        Without ``feedforward`` (the paper's eqs 9-11) velocity and acceleration are zero.  With it
        they are the first and second time derivatives of the position reference, by central
        differences on ``t`` (one-sided at the ends), so every trajectory (CSV included) gets them
        the way a PX4 trajectory generator would send them (trajectory_setpoint)."""
        t = as_times(t)
        pose = np.asarray(self.reference(t), dtype=float)
        table = np.zeros((t.size, layout.N_REF))
        table[:, : layout.N_REF_POSE] = pose
        if feedforward and t.size >= 3:
            vel = np.gradient(pose[:, 0:3], t, axis=0)
            table[:, 4:7] = vel
            table[:, 7:10] = np.gradient(vel, t, axis=0)
        return table
