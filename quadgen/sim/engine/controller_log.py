"""A controller-rate (400 Hz) log of one vehicle's flight, recorded around a simulator backend.

:class:`ControllerLog` wraps a :class:`quadgen.sim.engine.backend.Backend` and records, at every
``closed_loop_step`` of vehicle 0, the state the controller measured from (true state and noise),
the reference, the tuned gains, its commands and auxiliary outputs (attitude references phi_r and
theta_r of eq 10, thrust commands, PWM, status) and the lagged thrust the plant received.  Nothing
else changes: the flight is the same, bit for bit, as without the log.

Row k describes controller step k at time t = k dt: the state at t, what the controller commanded
from it, and the thrust the motors delivered over [t, t + dt].
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadgen.model import layout
from quadgen.sim.reference.angles import wrap

__all__ = ["ControllerLog", "unit_suffix"]

_ETA = slice(6, 9)
_AUX = {name: i for i, name in enumerate(layout.AUX)}

_UNITS = {"x": "m", "y": "m", "z": "m", "vx": "m_s", "vy": "m_s", "vz": "m_s", "ax": "m_s2", "ay": "m_s2",
          "az": "m_s2", "phi": "rad", "theta": "rad", "psi": "rad", "p": "rad_s", "q": "rad_s", "r": "rad_s",
          # eq 13: e_rate = k_P1 e_eta - eta_dot (1/s), v = k_P2 e_rate + k_D d/dt e_rate (k_D dimensionless)
          "kP1_att": "per_s", "kP1_psi": "per_s", "kP2_att": "per_s", "kP2_psi": "per_s", "kD_att": ""}


def unit_suffix(name: str) -> str:
    """``name`` with its unit as a suffix: ``x`` -> ``x_m``, ``vx_r`` -> ``vx_r_m_s``, ``kD_att`` -> ``kD_att``
    (no suffix: dimensionless)."""
    base = name[:-2] if name.endswith("_r") else name
    unit = _UNITS.get(base, "")
    return f"{name}_{unit}" if unit else name


class ControllerLog:
    """A backend that records vehicle 0 of every ``closed_loop_step`` (all other calls pass through)."""

    def __init__(self, backend: Any, dt: float) -> None:
        self._backend = backend
        self.dt = float(dt)
        self._rows: list[np.ndarray] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._backend, name)

    def closed_loop_step(self, x, motors, ctrl, ref, gains, d, noise, lag):  # the Backend's signature
        out = self._backend.closed_loop_step(x, motors, ctrl, ref, gains, d, noise, lag)
        _, motors_next, _, t_cmd, aux = out
        x0, n0, a0 = np.asarray(x)[0], np.asarray(noise)[0], np.asarray(aux)[0]
        e_meas = a0[_AUX["e_phi"]:_AUX["e_psi"] + 1]
        e_true = e_meas + n0[_ETA]
        e_true[2] = wrap(e_true[2])
        self._rows.append(np.concatenate([
            x0, np.asarray(ref)[0], [np.linalg.norm(e_true), a0[_AUX["phi_r"]], a0[_AUX["theta_r"]]],
            np.asarray(t_cmd)[0], np.asarray(motors_next)[0], a0[_AUX["pwm1"]:_AUX["pwm4"] + 1],
            np.asarray(gains)[0, list(layout.TUNED_INDEX)], [a0[_AUX["saturated"]], a0[_AUX["bad_input"]]],
        ]))
        return out

    def clear(self) -> None:
        """Forget the rows (before a new flight)."""
        self._rows.clear()

    def __len__(self) -> int:
        return len(self._rows)

    def columns(self) -> dict[str, np.ndarray]:
        """The log as named columns (names carry their units, see :func:`unit_suffix`)."""
        names = (["t_s"] + [unit_suffix(n) for n in layout.STATE] + [unit_suffix(n) for n in layout.REF]
                 + ["err_norm_rad", "phi_r_rad", "theta_r_rad"] + [f"T_cmd{i}_N" for i in range(1, 5)]
                 + [f"T{i}_N" for i in range(1, 5)] + [f"pwm{i}_us" for i in range(1, 5)]
                 + [unit_suffix(n) for n in layout.TUNED_GAINS] + ["saturated", "bad_input"])
        data = np.array(self._rows, dtype=float).reshape(len(self._rows), len(names) - 1)
        cols = {"t_s": np.round(np.arange(len(self._rows)) * self.dt, 9)}
        cols.update({n: data[:, i] for i, n in enumerate(names[1:])})
        for flag in ("saturated", "bad_input"):
            cols[flag] = cols[flag].astype(np.int64)
        return cols
