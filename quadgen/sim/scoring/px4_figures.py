"""The PX4 comparison's position figure of a flight in quadgen's simulator (docs/px4_sih.md, "Step
missions: what is measured"): for the square of steps, the position RMSE over each step's settled
window (from ``SETTLE_S`` after its switch to the next switch), median over the steps; for a curve,
the position RMSE over the window PX4 flies (the first hover, the lap and the second hover of the
paper's circuit).  Of the true position: the controller flies the measured one.
"""

from __future__ import annotations

import numpy as np

from quadgen.sim.reference.step_study import SquareSteps

__all__ = ["SETTLE_S", "circuit_window", "position_figure"]

#: A step's settled window starts this long after its switch (as the PX4 record's).
SETTLE_S = 3.0


def circuit_window(trajectory) -> tuple[float, float]:
    """The part of the paper's circuit PX4's circle mission flies: from the end of the take-off to the
    end of the second hover (s)."""
    t1, _, _, t4, _ = trajectory.phase_times
    return (t1, t4)


def position_figure(t: np.ndarray, x: np.ndarray, ref: np.ndarray, square: SquareSteps | None = None,
                    window: tuple[float, float] | None = None) -> np.ndarray:
    """Per vehicle (``x``, ``ref``: (steps, N, >= 3)), the square's settled RMSE (``square``) or the RMSE
    over ``window`` (m)."""
    e = np.linalg.norm(x[:, :, 0:3] - ref[:, :, 0:3], axis=2)
    if square is not None:
        per_step = []
        for ts in square.switch_times():
            m = (t >= ts + SETTLE_S) & (t < ts + square.hold_s)
            per_step.append(np.sqrt(np.mean(e[m] ** 2, axis=0)))
        return np.median(np.array(per_step), axis=0)
    if window is None:
        raise ValueError("position_figure needs the square or a window")
    m = (t >= window[0]) & (t <= window[1])
    return np.sqrt(np.mean(e[m] ** 2, axis=0))
