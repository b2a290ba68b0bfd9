"""A flight that left the flight envelope has diverged: where, when and why (docs/plausibility.md).

:func:`divergences` checks the logged agent-rate samples of a batched flight (every vehicle, every
agent step, 20 Hz: what :func:`quadgen.sim.engine.runner.fly` records for every backend) against
:data:`quadgen.model.plausibility.FLIGHT_BOUNDS`: a state or attitude error that is not finite, a
tilt of the thrust axis beyond 90 degrees, a distance from the reference beyond 100 m or a speed
beyond 100 m/s.  The first sample outside gives the time and the reason(s); a flight that never
leaves is None.  Every command reports a diverged flight the same way, :meth:`Divergence.text`
("diverged at t = 3.45 s (tilt 97 deg > 90 deg)"), in its JSON as :meth:`Divergence.to_dict`, and
exits with :data:`EXIT_DIVERGED`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from quadgen.model.plausibility import FLIGHT_BOUNDS
from quadgen.sim.reference.step_study import tilt_deg

__all__ = ["EXIT_DIVERGED", "Divergence", "divergences", "summary_line"]

#: Exit status of simulate, evaluate and robustness when a flight diverged (results written, then this).
EXIT_DIVERGED: Final[int] = 3


#: How a reason names each flight bound.
_LABEL: Final[dict[str, str]] = {"tilt": "tilt", "distance": "distance from the reference", "speed": "speed"}


@dataclass(frozen=True)
class Divergence:
    """Where a flight left the flight envelope: the time of the first sample outside and why."""

    t_s: float
    reason: str

    def text(self) -> str:
        """``diverged at t = 3.45 s (tilt 97 deg > 90 deg)``."""
        return f"diverged at t = {self.t_s:.2f} s ({self.reason})"

    def to_dict(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 9), "reason": self.reason}


def _reasons(x: np.ndarray, ref: np.ndarray, err: np.ndarray) -> list[str]:
    """Why one sample (state (12,), reference (>= 3,), error norm) lies outside, [] when inside."""
    if not (np.all(np.isfinite(x)) and np.isfinite(err)):
        return ["state not finite"]
    out = []
    checks = (("tilt", float(tilt_deg(x))), ("distance", float(np.linalg.norm(x[0:3] - ref[0:3]))),
              ("speed", float(np.linalg.norm(x[3:6]))))
    for name, value in checks:
        b = FLIGHT_BOUNDS[name]
        if value > b.high:
            out.append(f"{_LABEL[name]} {value:.3g} {b.unit} > {b.high:g} {b.unit}")
    return out


def divergences(t: np.ndarray, x: np.ndarray, ref: np.ndarray, err_norm: np.ndarray) -> list[Divergence | None]:
    """Per vehicle, where its flight left the flight envelope (None: it never did): ``t`` (T+1,), the true
    state ``x`` (T+1, N, 12), the reference ``ref`` (T+1, N, >= 3) and ||e_eta|| ``err_norm`` (T+1, N)."""
    x = np.asarray(x, dtype=float)
    ref = np.asarray(ref, dtype=float)
    err = np.asarray(err_norm, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        bad = ~(np.all(np.isfinite(x), axis=-1) & np.isfinite(err))
        bad |= tilt_deg(x) > FLIGHT_BOUNDS["tilt"].high
        # A reference axis that is NaN (not controlled) gives a NaN distance: not a divergence.
        bad |= np.linalg.norm(x[..., 0:3] - ref[..., 0:3], axis=-1) > FLIGHT_BOUNDS["distance"].high
        bad |= np.linalg.norm(x[..., 3:6], axis=-1) > FLIGHT_BOUNDS["speed"].high
    first = np.argmax(bad, axis=0)  # the first sample outside, per vehicle (0 where none is: masked below)
    out: list[Divergence | None] = [None] * x.shape[1]
    for i in np.flatnonzero(bad.any(axis=0)):
        k = int(first[i])
        with np.errstate(invalid="ignore", over="ignore"):
            out[i] = Divergence(t_s=float(t[k]), reason="; ".join(_reasons(x[k, i], ref[k, i], err[k, i])))
    return out


def summary_line(what: str, found: list[Divergence | None], seeds: list[int] | None = None) -> str:
    """``manual gains: diverged on 2 of 5 flights (seed 3: diverged at t = 4.05 s (...))``: the first one."""
    lost = [(i, d) for i, d in enumerate(found) if d is not None]
    if not lost:
        return f"{what}: no flight diverged"
    i, first = lost[0]
    name = f"seed {seeds[i]}" if seeds is not None else f"flight {i}"
    return f"{what}: diverged on {len(lost)} of {len(found)} flights ({name}: {first.text()})"
