"""How much measurement noise reaches the motors: the noise gain of the closed loop.

The measured state the controller sees is x + n (layout.STATE), n white with standard deviation
sigma_j per controller sample on channel j.  In the closed loop linearised at a trim point
(:mod:`quadgen.analysis.linearize`, ``JacobianFunctions.noise``),

    s_{k+1} = A s_k + B_n n_k,    T_cmd,k = C_T s_k + D_T n_k,

the stationary covariance of the state solves the discrete Lyapunov equation X = A X A^T + B_n B_n^T
(scipy.linalg.solve_discrete_lyapunov) and the motor commands' variance is C_T X C_T^T + D_T D_T^T.
``gain[i, j]`` is the RMS deviation of motor i's command (N) per unit standard deviation of white noise
on channel j alone: the filtered derivative of eq (13) (k_D N s/(s+N), N = 100 rad/s) passes
attitude and rate noise with gain about k_P1 (k_P2 + k_D N / (1 + N dt)) and k_P2 + k_D N / (1 + N dt)
in the first sample, which D_T carries.  The command is the one before the motor lag (the lag filters
what the rotors deliver, not what the controller asks).

Noise levels: quadgen's ``sensor_noise`` scenario (:mod:`quadgen.sim.conditions.disturbances`; its position and
velocity errors are coloured, a Gauss-Markov process of 0.5 s, so the white-noise figures are for its
attitude and rate channels) and PX4 SIH's IMU model (v1.14 ``sih.cpp``: gyro noise 0.14, 0.07, 0.03
rad/s per sample on x, y, z; PX4's own gyro low-pass, IMU_GYRO_CUTOFF, filters it before a controller
sees it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadgen.analysis.linearize import trim_jacobians
from quadgen.analysis.trim import TrimPoint
from quadgen.model import layout
from quadgen.model.params import Params
from quadgen.sim.conditions import disturbances as dist

#: PX4 v1.14 SIH gyro noise (rad/s, standard deviation per IMU sample, body x, y, z).
SIH_GYRO_NOISE_RPS: tuple[float, float, float] = (0.14, 0.07, 0.03)


@dataclass(frozen=True)
class NoiseGains:
    """RMS motor-command deviation (N) per unit white noise on each measured channel."""

    gain: np.ndarray          # (4 motors, 12 channels)

    def rms(self, std: np.ndarray) -> np.ndarray:
        """RMS command deviation of each motor (4,) for independent white noise of standard deviations
        ``std`` (12, layout.STATE order)."""
        std = np.asarray(std, dtype=float).reshape(layout.N_STATE)
        return np.sqrt((self.gain**2) @ (std**2))

    def per_channel(self) -> dict[str, float]:
        """Largest gain over the motors, per measured channel (N per unit of the channel)."""
        return {name: float(np.max(self.gain[:, j])) for j, name in enumerate(layout.STATE)}


def noise_gains(trim: TrimPoint, params: Params, gains: np.ndarray | None = None) -> NoiseGains:
    """The noise gains of the closed loop at ``trim`` (see module docstring).  ValueError when the
    linearised loop is not stable (no stationary covariance)."""
    import scipy.linalg as sla

    fns = trim_jacobians(trim, params)
    k = trim.gains if gains is None else np.asarray(gains, dtype=float)
    a_mat = np.asarray(fns.ab(trim.s, trim.ref, k, trim.rotation, trim.lag)[0])
    if not np.max(np.abs(np.linalg.eigvals(a_mat))) < 1.0:
        raise ValueError(f"{trim.name}: the closed loop is not stable, measurement noise has no stationary gain")
    b_n, c_t, d_t = (np.asarray(v) for v in fns.noise(trim.s, trim.ref, k, trim.rotation, trim.lag))
    gain = np.zeros((layout.N_MOTORS, layout.N_STATE))
    for j in range(layout.N_STATE):
        b = b_n[:, j: j + 1]
        x = sla.solve_discrete_lyapunov(a_mat, b @ b.T)
        var = np.einsum("in,nm,im->i", c_t, x, c_t) + d_t[:, j] ** 2
        gain[:, j] = np.sqrt(np.maximum(var, 0.0))
    return NoiseGains(gain)


def sensor_noise_std(which: str = "sensor_noise") -> np.ndarray:
    """Noise standard deviations (12, layout.STATE): ``"sensor_noise"`` (quadgen's scenario) or
    ``"sih_gyro"`` (PX4 SIH's gyro noise on p, q, r, nothing elsewhere)."""
    if which == "sensor_noise":
        return dist.sensor_noise_std()
    if which == "sih_gyro":
        std = np.zeros(layout.N_STATE)
        std[[layout.STATE.index(n) for n in ("p", "q", "r")]] = SIH_GYRO_NOISE_RPS
        return std
    raise ValueError(f"unknown noise level {which!r}: sensor_noise or sih_gyro")
