"""The largest first-order motor time constant a gain set tolerates, at a trim point.

The closed loop with a motor lag tau (the motor law, eqs M1-M3 of quadgen/model/motor.py, in
:mod:`quadgen.analysis.trim`) is linearised for increasing tau; two criteria:

- ``stability``: the spectral radius of the discrete closed loop below 1;
- ``margins``: stable, and every loop cut at the plant input (roll, pitch, yaw torque and collective
  thrust, :mod:`quadgen.analysis.linearize`) keeps a gain margin of at least ``min_gm_db`` in either
  direction and a phase margin of at least ``min_pm_deg`` (default 6 dB and 45 degrees, the classical
  requirement for flight-control loops, e.g. MIL-F-9490D).

Search: tau on a log grid (TAU_GRID, 1 ms to TAU_CAP) up to the first failure, then bisection between
the last pass and that failure to TAU_TOL.  The result is the largest tau *evaluated* passing; the
search assumes the passing tau form an interval [0, tau_max) (it reports the first crossing it finds).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from quadgen.analysis.linearize import CHANNELS, linearize, modes
from quadgen.analysis.margins import Margins, all_loop_margins, loop_margins, loop_transfer
from quadgen.analysis.trim import TrimError, TrimPoint, trim_point
from quadgen.model.params import Params

#: Largest motor time constant searched (s).
TAU_CAP = 1.0
#: Bisection tolerance (s).
TAU_TOL = 1e-4
#: Scan of the search before the bisection (s).
TAU_GRID: np.ndarray = np.geomspace(1e-3, TAU_CAP, 31)
#: Default margin requirement.
MIN_GM_DB = 6.0
MIN_PM_DEG = 45.0
#: Frequency points of the margins during the search (linearize's report uses its own, denser grid).
MARGIN_GRID = 1500

CRITERIA: tuple[str, ...] = ("stability", "margins")


@dataclass(frozen=True)
class TauLimit:
    """Result of the search for one criterion."""

    criterion: str
    tau_max_s: float           # largest tau evaluated meeting the criterion (0.0 when tau = 0 fails)
    tau_fail_s: float | None   # smallest tau evaluated failing above it (None when capped)
    capped: bool               # meets it up to TAU_CAP
    limited_by: str | None     # what fails first (a mode's dominant state, a loop and its margin)
    evaluations: int

    def as_dict(self) -> dict:
        """JSON-friendly description."""
        return {"criterion": self.criterion, "tau_max_s": self.tau_max_s, "tau_fail_s": self.tau_fail_s,
                "capped": self.capped, "limited_by": self.limited_by, "evaluations": self.evaluations}


def margins_short(margins: dict[str, Margins], min_gm_db: float, min_pm_deg: float) -> str | None:
    """The first loop below the margin requirement, as text ("thrust loop: PM 44.1 deg"); None if none."""
    worst: tuple[float, str] | None = None
    for ch in CHANNELS:
        m = margins[ch]
        for value, need, text in ((m.upper_gain_margin_db, min_gm_db, "GM up {:.2f} dB"),
                                  (m.lower_gain_margin_db, min_gm_db, "GM down {:.2f} dB"),
                                  (m.phase_margin_deg, min_pm_deg, "PM {:.2f} deg")):
            if value < need:
                short = (need - value) / need
                if worst is None or short > worst[0]:
                    worst = (short, f"{ch} loop: " + text.format(value))
    return None if worst is None else worst[1]


def tau_check(at: str, params: Params, gains: np.ndarray | None, criterion: str, d: np.ndarray | None = None,
              min_gm_db: float = MIN_GM_DB, min_pm_deg: float = MIN_PM_DEG, feedforward: bool = False
              ) -> Callable[[float], tuple[bool, str | None]]:
    """f(tau) -> (meets the criterion, what fails) for one gain set at trim point ``at``."""
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}: choose one of {', '.join(CRITERIA)}")

    def check(tau: float) -> tuple[bool, str | None]:
        try:
            trim: TrimPoint = trim_point(at, params, gains, d=d, motor_tau_s=tau, feedforward=feedforward)
        except TrimError as exc:
            return False, f"no trim: {exc}"
        lin = linearize(trim, params)
        rho = lin.spectral_radius
        if not rho < 1.0:
            return False, f"unstable mode ({modes(lin.A, lin.dt)[0].state}, |z| = {rho:.6f})"
        if criterion == "stability":
            return True, None
        mar = {ch: loop_margins(loop_transfer(trim, params, ch), ch, n_grid=MARGIN_GRID) for ch in CHANNELS}
        why = margins_short(mar, min_gm_db, min_pm_deg)
        return why is None, why

    return check


def search_tau(check: Callable[[float], tuple[bool, str | None]], criterion: str, cap: float = TAU_CAP,
               tol: float = TAU_TOL, grid: np.ndarray | None = None) -> TauLimit:
    """Largest tau passing ``check``: the scan over ``grid`` (default TAU_GRID up to ``cap``), then
    bisection between the last pass and the first failure to ``tol``."""
    grid = TAU_GRID if grid is None else np.asarray(grid, dtype=float)
    grid = grid[grid <= cap]
    count = 1
    ok, why = check(0.0)
    if not ok:
        return TauLimit(criterion, 0.0, 0.0, False, why, count)
    lo, hi, why_hi = 0.0, math.nan, None
    for tau in grid:
        count += 1
        ok, why = check(float(tau))
        if ok:
            lo = float(tau)
        else:
            hi, why_hi = float(tau), why
            break
    if math.isnan(hi):
        return TauLimit(criterion, lo, None, True, None, count)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        count += 1
        ok, why = check(mid)
        if ok:
            lo = mid
        else:
            hi, why_hi = mid, why
    return TauLimit(criterion, lo, hi, False, why_hi, count)


def max_motor_tau(at: str, params: Params, gains: np.ndarray | None = None, criterion: str = "stability",
                  d: np.ndarray | None = None, min_gm_db: float = MIN_GM_DB, min_pm_deg: float = MIN_PM_DEG,
                  cap: float = TAU_CAP, tol: float = TAU_TOL, feedforward: bool = False) -> TauLimit:
    """The largest motor time constant (s) the gain set ``gains`` (default: manual) tolerates at trim
    point ``at`` by ``criterion`` ("stability" or "margins"), see the module docstring."""
    check = tau_check(at, params, gains, criterion, d, min_gm_db, min_pm_deg, feedforward)
    return search_tau(check, criterion, cap, tol)


def margin_table(at: str, params: Params, gains: np.ndarray | None, taus: tuple[float, ...],
                 d: np.ndarray | None = None) -> list[dict]:
    """Spectral radius and loop margins at each motor time constant of ``taus`` (for reports)."""
    rows = []
    for tau in taus:
        trim = trim_point(at, params, gains, d=d, motor_tau_s=tau)
        lin = linearize(trim, params)
        mar = all_loop_margins(trim, params)
        rows.append({"motor_tau_s": float(tau), "spectral_radius": lin.spectral_radius,
                     "margins": {ch: m.as_dict() for ch, m in mar.items()}})
    return rows
