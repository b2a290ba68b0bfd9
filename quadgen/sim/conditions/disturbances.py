"""Disturbance building blocks (docs/spec.md section 7), pure numpy, batched over N vehicles.

Each block produces part of the plant disturbance vector ``d`` (:data:`quadgen.model.layout.DIST`:
wind_n, wind_e, wind_d, drag_xy, drag_z, rotor_inertia, f_n, f_e, f_d), of the measurement noise
(an ``(N, 12)`` array in the :data:`quadgen.model.layout.STATE` layout, added to the true state to
form the controller's measurement).  Random blocks take their standard
normal draws as arguments, so the caller (:class:`quadgen.sim.conditions.disturbance_process.DisturbanceProcess`) owns
the per-vehicle generators and can draw many controller steps at once.

Models and default magnitudes (the sources are cited where each constant is defined):

- Dryden turbulence, the low-altitude model (h < 1000 ft) of MIL-F-8785C section 3.7 and
  MIL-HDBK-1797, as exact discretisations of the forming filters: :class:`DrydenTurbulence`.
- Discrete gusts, the "1 - cos" shape of MIL-F-8785C section 3.7: :class:`Gust`, :class:`GustField`.
- Steady mean wind: a constant NED vector (set by the scenario).
- Sensor noise: white Gaussian on position, velocity, attitude and body rates: :func:`sensor_noise_std`.
- GPS: constant bias plus random walk on position only: :class:`GpsError`.
- Motor lag: first-order, the motor law of :mod:`quadgen.model.motor` (eqs M1-M3); the time constant
  of the ``motor_lag`` scenarios is :data:`MOTOR_TAU_S`.
- Linear rotor drag and rotor inertia: constants :data:`ROTOR_DRAG_XY`, :data:`ROTOR_DRAG_Z`,
  :data:`ROTOR_INERTIA`.

Wind acts on the airframe only through the rotor-drag term of the plant
(``quadgen.model.dynamics``: a = -R D R^T (v - wind)), so wind without drag has no effect.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

# --------------------------------------------------------------------------------------------------
# Constants and their sources
# --------------------------------------------------------------------------------------------------

#: Feet to metres (the MIL-F-8785C length-scale formulas are in feet).
FT: Final[float] = 0.3048

#: Lower altitude clamp for the Dryden length scales (m): 10 ft, the lower limit of the MIL-F-8785C
#: low-altitude model (L_w = h would otherwise vanish on the ground).
DRYDEN_MIN_ALTITUDE_M: Final[float] = 3.048
#: Upper altitude clamp (m): 1000 ft, the top of the low-altitude model.
DRYDEN_MAX_ALTITUDE_M: Final[float] = 304.8
#: Minimum airspeed in the forming filters (m/s).  The Dryden filters are written for an aircraft
#: flying through frozen turbulence at airspeed V (Taylor's hypothesis); a hovering multicopter in
#: still mean air would see no time variation at all.  quadgen floors V at 1 m/s, which keeps the
#: turbulence evolving on the time scale L/V (u-gust correlation time about 23 s at 3 m).
DRYDEN_MIN_AIRSPEED_MPS: Final[float] = 1.0
#: Default wind speed at 20 ft (m/s) of the ``wind`` scenario: 5 m/s (about 10 kn, below the 15 kn of
#: MIL-F-8785C "light" turbulence).  sigma_w = 0.1 W20 = 0.5 m/s and, at the task's 2 m (clamped to
#: 10 ft), sigma_u = sigma_v = 0.98 m/s.
W20_DEFAULT_MPS: Final[float] = 5.0

#: Linear rotor (momentum) drag in the body xy plane, acceleration per unit airspeed (1/s): PX4's
#: EKF2_MCOEF default, 0.15 1/s (src/modules/ekf2/params_drag.yaml, "propeller momentum drag").
ROTOR_DRAG_XY: Final[float] = 0.15
#: Linear drag along body z (1/s): an engineering choice, a third of ROTOR_DRAG_XY (no PX4 parameter
#: models the axial inflow damping of the rotors).
ROTOR_DRAG_Z: Final[float] = 0.05
#: Rotor inertia for the gyroscopic torque (kg m^2), estimated for the paper's 10-inch propeller
#: (table 3: m_prop = 0.01 kg, r = 0.125 m): a uniform bar of length 2r has m (2r)^2 / 12 = 5.2e-5;
#: a tapered blade carries its mass nearer the hub, about half of that, 2.6e-5; the motor bell
#: (about 20 g at 14 mm) adds 4e-6.  Total about 3e-5 kg m^2.
ROTOR_INERTIA: Final[float] = 3.0e-5
#: Motor time constant (s): PX4's SITL Gazebo motor model for the x500/Iris class (10-inch props)
#: uses timeConstantUp = 0.0125 s and timeConstantDown = 0.025 s (PX4-gazebo-models,
#: MulticopterMotorModel); quadgen uses the slower one for both directions.  The vehicle's own
#: (``[vehicle] motor_tau_s``) is 0; this is the value of the ``motor_lag`` and ``outdoor`` scenarios.
MOTOR_TAU_S: Final[float] = 0.025

#: White noise on the estimated position (m, per axis, each controller step).  The controller sees
#: the EKF2 output, not raw GNSS fixes: PX4's EKF2_GPS_P_NOISE = 0.5 m (default,
#: src/modules/ekf2/params_gnss.yaml) is the per-fix measurement
#: noise at 5-10 Hz, whose slowly varying part is :class:`GpsError`; the step-to-step jitter of the
#: fused estimate is about a tenth of it.
#: Correlation time (s) of the position and velocity estimate errors.  The controller sees the EKF2
#: output, a low-passed fusion of GPS and IMU, not raw GNSS fixes: its error is coloured
#: (first-order Gauss-Markov), not white at 400 Hz.  White 5 cm noise on z through the altitude
#: loop's k_P1,z k_P2,z = 176 1/s^2 would ask for +-9 m/s^2 every 2.5 ms and saturate the motors.
ESTIMATE_CORR_S: Final[float] = 0.5
POS_NOISE_M: Final[tuple[float, float, float]] = (0.05, 0.05, 0.05)
#: White noise on the estimated velocity (m/s): a tenth of EKF2_GPS_V_NOISE = 0.3 m/s, as above.
VEL_NOISE_MPS: Final[tuple[float, float, float]] = (0.03, 0.03, 0.03)
#: White noise on the attitude estimate (rad): 0.3 deg roll and pitch, 0.6 deg yaw, typical of the
#: EKF2 tilt and magnetometer-aided heading accuracy of a Pixhawk-class autopilot in hover (a
#: quadgen choice; no PX4 parameter states it).
ATT_NOISE_RAD: Final[tuple[float, float, float]] = (0.005, 0.005, 0.01)
#: White noise on the body rates (rad/s): PX4's EKF2_GYR_NOISE default, 0.015 rad/s (the rate noise
#: EKF2 assumes); the raw ICM-20602 density of 0.004 deg/s/sqrt(Hz) would give only 0.001 rad/s over
#: 200 Hz: airframe vibration dominates in flight.
RATE_NOISE_RPS: Final[tuple[float, float, float]] = (0.015, 0.015, 0.015)
#: Standard deviation of the constant GPS position bias drawn per vehicle and episode (m, NED):
#: 1 m horizontal (the offset the paper reports outdoors, the order of a u-blox M8N CEP of 2.5 m
#: after the local origin is set), 0.3 m vertical (PX4 uses the barometer as height reference).
#: With the origin set at arming (:class:`GpsError`, the default) it cancels in the tracking errors.
GPS_BIAS_STD_M: Final[tuple[float, float, float]] = (1.0, 1.0, 0.3)
#: GPS random walk (m / sqrt(s), NED): 0.05 m/sqrt(s) horizontal, about 0.34 m of drift over a 45 s
#: flight; 0.03 m/sqrt(s) vertical.
GPS_WALK_M_SQRT_S: Final[tuple[float, float, float]] = (0.05, 0.05, 0.03)


# --------------------------------------------------------------------------------------------------
# Dryden turbulence
# --------------------------------------------------------------------------------------------------


def dryden_scales(altitude_m: np.ndarray, w20_mps: np.ndarray | float,
                  min_altitude_m: float = DRYDEN_MIN_ALTITUDE_M) -> tuple[np.ndarray, np.ndarray]:
    """Length scales (m) and intensities (m/s) of the low-altitude Dryden model, shape (N, 3).

    MIL-F-8785C section 3.7 / MIL-HDBK-1797, low altitude (h in feet, 10 ft < h < 1000 ft; h is
    clamped to that range)::

        L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2
        sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

    Columns are (u, v, w): along the mean wind, across it (to the right), vertical (down).
    """
    h = np.minimum(np.maximum(np.asarray(altitude_m, dtype=float), min_altitude_m), DRYDEN_MAX_ALTITUDE_M)
    # In feet: L_u = h_ft / den^1.2 ft, i.e. h_m / den^1.2 m, with den = 0.177 + 0.000823 h_ft.
    log_den = np.log(0.177 + (0.000823 / FT) * h)
    lengths = np.empty(h.shape + (3,))
    sigmas = np.empty(h.shape + (3,))
    lengths[..., 0] = h * np.exp(-1.2 * log_den)
    lengths[..., 1] = lengths[..., 0]
    lengths[..., 2] = h
    sigmas[..., 2] = 0.1 * np.asarray(w20_mps, dtype=float)
    sigmas[..., 0] = sigmas[..., 2] * np.exp(-0.4 * log_den)
    sigmas[..., 1] = sigmas[..., 0]
    return lengths, sigmas


class DrydenTurbulence:
    """Batched Dryden forming filters, discretised exactly, in normalised coordinates.

    The MIL-F-8785C spectra (velocity form, V the airspeed, T = L/V the correlation time) are
    produced by the forming filters driven by white noise::

        H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)
        H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2   (H_w alike)

    Each filter is realised in coordinates in which its stationary covariance is the identity:
    first order ``z' = a z + sqrt(1 - a^2) xi`` with ``a = exp(-x)``; second order (double pole at
    -1/T) ``z' = Phi(x) z + L xi`` with, for ``x = dt / T``::

        Phi(x) = e^-x [[1 + x, x], [-x, 1 - x]],   L L^T = I - Phi Phi^T,   output (z1 + sqrt(3) z2) / 2

    (``L L^T`` has entries P(3, 2x), 2 x^2 e^-2x and P(3, 2x) + 4 x e^-2x, P the regularised
    incomplete gamma function).  This samples the continuous process exactly at the controller
    period (no Euler or Tustin error, for any dt / T): the output has variance sigma^2 and
    autocorrelation ``sigma^2 e^-s`` (u) and ``sigma^2 e^-s (1 - s/2)`` (v, w) at lag
    ``s = tau / T``.  Because the state is normalised, a change of altitude or airspeed changes L and
    sigma without a transient.

    :meth:`run` advances K steps with the coefficients held (computed from the altitude and airspeed
    given), vectorised over time by a doubling scan (``Phi(x)^m = Phi(m x)``): log2(K) passes of
    array operations instead of K Python-level steps.

    State ``z`` (N, 5) and noise columns, in this order: u, v1, w1, v2, w2 (v1, v2 the two states of
    the v filter).  Since ``Phi(x) = e^-x (I + x [[1, 1], [-1, -1]])`` with a nilpotent second term,
    the sum ``c = z1 + z2`` of a pair decays as a first-order filter (``c' = e^-x c + ...``) and
    ``z1' = e^-x z1 + x e^-x c + ...``: internally the filters run in the states
    ``c = (u, v1 + v2, w1 + w2)`` and ``a = (v1, w1)``, the cheapest form of the scan.
    """

    N_NOISE: Final[int] = 5
    _SQRT3: Final[float] = math.sqrt(3.0)

    def __init__(self, num_envs: int, dt: float, min_airspeed_mps: float = DRYDEN_MIN_AIRSPEED_MPS,
                 min_altitude_m: float = DRYDEN_MIN_ALTITUDE_M) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs!r}")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        if not min_airspeed_mps > 0:
            raise ValueError(f"min_airspeed_mps must be positive, got {min_airspeed_mps!r}")
        if not min_altitude_m > 0:
            raise ValueError(f"min_altitude_m must be positive, got {min_altitude_m!r}")
        self.num_envs = int(num_envs)
        self.dt = float(dt)
        self.min_airspeed_mps = float(min_airspeed_mps)
        self.min_altitude_m = float(min_altitude_m)
        self._c = np.zeros((self.num_envs, 3))
        self._a = np.zeros((self.num_envs, 2))

    @property
    def z(self) -> np.ndarray:
        """Normalised state (N, 5): u, v1, w1, v2, w2 (a copy)."""
        return np.concatenate([self._c[:, :1], self._a, self._c[:, 1:] - self._a], axis=1)

    @z.setter
    def z(self, value: np.ndarray) -> None:
        value = np.asarray(value, dtype=float)
        if value.shape != (self.num_envs, 5):
            raise ValueError(f"z must have shape ({self.num_envs}, 5), got {value.shape}")
        self._a = value[:, 1:3].copy()
        self._c = np.concatenate([value[:, :1], value[:, 1:3] + value[:, 3:5]], axis=1)

    def reset(self, xi: np.ndarray) -> None:
        """Start in the stationary distribution: ``xi`` are (N, 5) standard normal draws."""
        self.z = xi

    def get_state(self) -> dict[str, np.ndarray]:
        """The internal states, bit for bit (``z`` goes through a sum and is exact only to rounding)."""
        return {"c": self._c.copy(), "a": self._a.copy()}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`get_state`."""
        c, a = np.array(state["c"], dtype=float), np.array(state["a"], dtype=float)
        if c.shape != (self.num_envs, 3) or a.shape != (self.num_envs, 2):
            raise ValueError(f"Dryden state of shapes {c.shape}, {a.shape} for {self.num_envs} vehicles")
        self._c, self._a = c, a

    def step_ratio(self, altitude_m: np.ndarray, airspeed_mps: np.ndarray,
                   w20_mps: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """``x = dt V / L`` (N, 3) per channel (u, v, w) and the intensities sigma (N, 3)."""
        lengths, sigmas = dryden_scales(altitude_m, w20_mps, self.min_altitude_m)
        v = self.dt * np.maximum(np.asarray(airspeed_mps, dtype=float), self.min_airspeed_mps)
        return v[..., None] / lengths, sigmas

    @staticmethod
    def drive(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise gains of one step, for ``x`` (..., 3) = dt / T of (u, v, w).

        Returns (g1, g2, g_a): ``c += g1 * xi[0:3] + g2 * xi[2:5]`` and ``a += g_a * xi[1:3]``,
        from the Cholesky factor [[l11, 0], [l21, l22]] of ``I - Phi Phi^T`` of each pair.
        """
        from scipy.special import gammainc

        xs = x[..., 1:]
        y = 2.0 * xs
        q11 = gammainc(3.0, y)
        e2 = np.exp(-y)
        q12 = y * xs * e2
        q22 = q11 + 2.0 * y * e2
        l11 = np.sqrt(q11)
        l21 = np.divide(q12, l11, out=np.zeros_like(q12), where=l11 > 0)
        l22 = np.sqrt(np.maximum(q22 - l21 * l21, 0.0))
        g1 = np.empty(x.shape)
        g2 = np.zeros(x.shape)
        g1[..., 0] = np.sqrt(-np.expm1(-2.0 * x[..., 0]))
        g1[..., 1:] = l11 + l21
        g2[..., 1:] = l22
        return g1, g2, l11

    @staticmethod
    @functools.lru_cache(maxsize=16)
    def _shifts(k_steps: int) -> tuple[tuple[int, ...], np.ndarray]:
        """Shifts 1, 2, 4, ... below K of the doubling scan (at least 1) and them as (M, 1, 1)."""
        shifts = tuple(1 << p for p in range(max(1, (k_steps - 1).bit_length())))
        powers = np.array(shifts, dtype=float)[:, None, None]
        powers.flags.writeable = False
        return shifts, powers

    def run(self, altitude_m: np.ndarray, airspeed_mps: np.ndarray, w20_mps: np.ndarray | float,
            xi: np.ndarray, heading_rad: np.ndarray | None = None) -> np.ndarray:
        """Advance K steps with coefficients held; returns the wind (K, N, 3) in m/s.

        ``altitude_m`` (N,) is the height above ground (``-z``); ``airspeed_mps`` (N,) the speed of
        the vehicle relative to the mean air (floored at ``min_airspeed_mps``); ``xi`` (K, N, 5)
        standard normal draws (columns u, v1, w1, v2, w2).  Output k is the turbulence after step
        k + 1, in turbulence axes (u, v, w), or in NED when the mean-wind heading ``heading_rad``
        (N,) is given (see :func:`wind_axes_to_ned`).
        """
        if xi.ndim != 3 or xi.shape[1] != self.num_envs or xi.shape[2] != 5:
            raise ValueError(f"xi must have shape (K, {self.num_envs}, 5), got {xi.shape}")
        k_steps = xi.shape[0]
        x, sigmas = self.step_ratio(altitude_m, airspeed_mps, w20_mps)
        shifts, powers = self._shifts(k_steps)
        xm = x[None, :, :] * powers                          # (M, N, 3): m dt / T
        em = np.exp(-xm)                                     # Phi^m = e^-mx (I + m x Nil)
        exm = em[..., 1:] * xm[..., 1:]
        g1, g2, ga = self.drive(x)
        c = g1 * xi[:, :, 0:3]
        c += g2 * xi[:, :, 2:5]
        a = ga * xi[:, :, 1:3]
        zc, za = self._c, self._a
        c[0] += em[0] * zc
        a[0] += em[0, :, 1:] * za + exm[0] * zc[:, 1:]
        # Doubling scan: after the pass with shift s, state k sums Phi^(k-j) (drive j) over
        # k - 2s < j <= k.  Both increments are formed from the old values before either is added.
        for i, s in enumerate(shifts):
            if s >= k_steps:
                break
            cp = c[:-s]
            dc = em[i] * cp
            da = em[i, :, 1:] * a[:-s]
            da += exm[i] * cp[:, :, 1:]
            c[s:] += dc
            a[s:] += da
        self._c = c[-1].copy()
        self._a = a[-1].copy()
        # u = sigma_u c0; v = sigma_v (v1 + sqrt3 v2) / 2 = sigma_v (sqrt3 c1 + (1 - sqrt3) a0) / 2.
        coef_c = 0.5 * self._SQRT3 * sigmas
        coef_c[:, 0] = sigmas[:, 0]
        w = c * coef_c
        w[:, :, 1:] += a * (0.5 * (1.0 - self._SQRT3) * sigmas[:, 1:])
        if heading_rad is None:
            return w
        return wind_axes_to_ned(w, np.asarray(heading_rad, dtype=float))


def wind_axes_to_ned(uvw: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
    """Rotate turbulence (u along the mean-wind heading, v to its right, w down) into NED.

    ``heading_rad`` (N,) is the direction the mean wind blows towards, from north towards east
    (MIL-F-8785C aligns the low-altitude turbulence axes with the mean wind).  ``uvw`` (..., N, 3).
    """
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    out = np.empty_like(uvw)
    out[..., 0] = c * uvw[..., 0] - s * uvw[..., 1]
    out[..., 1] = s * uvw[..., 0] + c * uvw[..., 1]
    out[..., 2] = uvw[..., 2]
    return out


# --------------------------------------------------------------------------------------------------
# Discrete gusts
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Gust:
    """A discrete "1 - cos" gust of peak ``amplitude_mps`` along ``direction_ned``.

    MIL-F-8785C (section 3.7, discrete gusts) writes the gust in distance x as ``v = V_m / 2 (1 - cos(pi x / d_m))``,
    rising over the gust length d_m.  quadgen applies it in time and uses the full pulse (rise over
    half the duration, fall back over the other half), the usual "1 - cos" gust of the certification
    codes: ``v(t) = A / 2 (1 - cos(2 pi (t - start) / duration))`` for start <= t <= start + duration,
    zero outside, peak A in the middle.  The direction is normalised.
    """

    amplitude_mps: float
    start_s: float
    duration_s: float
    direction_ned: tuple[float, float, float] = (0.0, 1.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("amplitude_mps", "start_s", "duration_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"Gust.{name} must be a finite number, got {value!r}")
        if not self.duration_s > 0:
            raise ValueError(f"Gust.duration_s must be positive, got {self.duration_s!r}")
        if self.amplitude_mps < 0:
            raise ValueError(f"Gust.amplitude_mps must not be negative, got {self.amplitude_mps!r}")
        d = np.asarray(self.direction_ned, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 0:
            raise ValueError(f"Gust.direction_ned must be a nonzero finite 3-vector, got {self.direction_ned!r}")

    @property
    def unit_direction(self) -> np.ndarray:
        """Normalised direction (NED)."""
        d = np.asarray(self.direction_ned, dtype=float)
        return d / np.linalg.norm(d)

    @property
    def end_s(self) -> float:
        """End of the gust (s)."""
        return self.start_s + self.duration_s

    def shape(self, t: np.ndarray) -> np.ndarray:
        """Gust profile in [0, 1] at times ``t`` (1 at the middle of the gust)."""
        t = np.asarray(t, dtype=float)
        s = (t - self.start_s) / self.duration_s
        inside = (s >= 0.0) & (s <= 1.0)
        return np.where(inside, 0.5 * (1.0 - np.cos(2.0 * math.pi * s)), 0.0)

    def velocity(self, t: np.ndarray) -> np.ndarray:
        """Gust wind velocity (len(t), 3) in NED (m/s)."""
        return self.amplitude_mps * self.shape(t)[:, None] * self.unit_direction


class GustField:
    """Several gusts for N vehicles, each vehicle with its own amplitude scale and heading offset.

    ``heading_offset_rad`` rotates the horizontal part of every gust direction about the down axis
    (used to randomise the wind heading per vehicle together with the mean wind and turbulence).
    """

    def __init__(self, gusts: Sequence[Gust], num_envs: int) -> None:
        self.gusts = tuple(gusts)
        self.num_envs = int(num_envs)
        self._vectors = [np.zeros((self.num_envs, 3)) for _ in self.gusts]
        self.set_vehicles(np.ones(self.num_envs), np.zeros(self.num_envs))

    def set_vehicles(self, amplitude_scale: np.ndarray, heading_offset_rad: np.ndarray) -> None:
        """Per-vehicle amplitude scale (N,) and heading offset (N,)."""
        scale = np.broadcast_to(np.asarray(amplitude_scale, dtype=float), (self.num_envs,))
        heading = np.broadcast_to(np.asarray(heading_offset_rad, dtype=float), (self.num_envs,))
        for g, vec in zip(self.gusts, self._vectors, strict=True):
            base = np.broadcast_to(g.amplitude_mps * g.unit_direction, (self.num_envs, 3))
            vec[:] = wind_axes_to_ned(base, heading) * scale[:, None]

    def add_to(self, t: np.ndarray, out: np.ndarray) -> bool:
        """Add the gust wind at times ``t`` (K,) to ``out`` (K, N, 3); False if no gust is active."""
        t = np.asarray(t, dtype=float)
        t0, t1 = float(t[0]), float(t[-1])
        active = False
        for g, vec in zip(self.gusts, self._vectors, strict=True):
            if t1 < g.start_s or t0 > g.end_s:
                continue
            active = True
            out += g.shape(t)[:, None, None] * vec[None, :, :]
        return active


# --------------------------------------------------------------------------------------------------
# Sensor noise, GPS error
# --------------------------------------------------------------------------------------------------


def sensor_noise_std(pos_m: Sequence[float] = POS_NOISE_M, vel_mps: Sequence[float] = VEL_NOISE_MPS,
                     att_rad: Sequence[float] = ATT_NOISE_RAD,
                     rate_rps: Sequence[float] = RATE_NOISE_RPS) -> np.ndarray:
    """Standard deviations (12,) of the white measurement noise, in the layout.STATE order."""
    std = np.concatenate([np.asarray(v, dtype=float).reshape(3) for v in (pos_m, vel_mps, att_rad, rate_rps)])
    if not np.all(np.isfinite(std)) or np.any(std < 0):
        raise ValueError(f"sensor noise standard deviations must be finite and >= 0, got {std.tolist()}")
    return std


class GpsError:
    """GPS position error per vehicle: a constant bias plus a random walk (NED, m).

    The bias is ``bias_std * xi`` drawn at each reset (the offset between the GNSS-based estimate
    and the truth); the walk starts at zero and grows by ``walk * sqrt(dt) * xi`` each controller
    step.  Added to the position part of the measurement noise only (nothing to velocity).

    ``origin_at_arming`` (the default) is what PX4 does: EKF2 sets the local origin, and the
    take-off setpoint, at the *estimated* position when the vehicle arms, so a constant bias shifts
    the whole flight in true coordinates but cancels in every tracking error; the controller sees
    only the drift since arming (the walk), and :meth:`run` returns that.  Without it the bias is
    added too: a take-off setpoint fixed in true coordinates, which the vehicle sees at arming as a
    position error of the size of the bias (on the ground it then asks for a saturated tilt).
    """

    def __init__(self, num_envs: int, dt: float, bias_std_m: Sequence[float] = GPS_BIAS_STD_M,
                 walk_m_sqrt_s: Sequence[float] = GPS_WALK_M_SQRT_S, origin_at_arming: bool = True) -> None:
        self.num_envs = int(num_envs)
        self.dt = float(dt)
        self.origin_at_arming = bool(origin_at_arming)
        self.bias_std = np.asarray(bias_std_m, dtype=float).reshape(3)
        self.walk = np.asarray(walk_m_sqrt_s, dtype=float).reshape(3)
        if np.any(self.bias_std < 0) or np.any(self.walk < 0):
            raise ValueError("GPS bias and walk magnitudes must not be negative")
        self.bias = np.zeros((self.num_envs, 3))
        self.position = np.zeros((self.num_envs, 3))
        self.scale = np.ones(self.num_envs)

    def reset(self, xi_bias: np.ndarray, scale: np.ndarray | float = 1.0) -> None:
        """New bias from (N, 3) standard normals, walk back to zero; ``scale`` (N,) multiplies both."""
        self.scale = np.broadcast_to(np.asarray(scale, dtype=float), (self.num_envs,)).copy()
        self.bias = self.bias_std * np.asarray(xi_bias, dtype=float).reshape(self.num_envs, 3) * self.scale[:, None]
        self.position = np.zeros((self.num_envs, 3))

    def run(self, xi: np.ndarray) -> np.ndarray:
        """Advance K steps from (K, N, 3) standard normals; returns the error (K, N, 3) the controller
        sees after each (the walk, plus the bias unless ``origin_at_arming``)."""
        inc = xi * ((self.walk * math.sqrt(self.dt))[None, :] * self.scale[:, None])
        walk = np.cumsum(inc, axis=0)
        walk += self.position
        self.position = walk[-1].copy()
        if not self.origin_at_arming:
            walk += self.bias
        return walk
