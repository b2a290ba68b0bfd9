"""A disturbance scenario's configuration (docs/spec.md section 7): which disturbances are on and
their magnitudes (:class:`ScenarioConfig`, defaults and their sources in :mod:`quadgen.sim.conditions.disturbances`),
and the per-vehicle values that replace them for one episode (:class:`EpisodeOverrides`, domain
randomisation).

Named scenarios are looked up with :func:`quadgen.sim.conditions.scenarios.get_scenario`; a scenario in TOML is
read by :mod:`quadgen.sim.conditions.scenario_files`;
:class:`quadgen.sim.conditions.disturbance_process.DisturbanceProcess`
turns a configuration into the disturbances the simulator flies.
"""

from __future__ import annotations

import math
from dataclasses import InitVar, asdict, dataclass, field, fields, replace
from typing import Any, Final

import numpy as np

from quadgen.sim.conditions import disturbances as dist
from quadgen.sim.conditions.disturbances import Gust

__all__ = ["DEFAULT_GUSTS", "FACTORS", "EpisodeOverrides", "ScenarioConfig", "ScenarioError"]


class ScenarioError(ValueError):
    """A scenario is unknown or its configuration is invalid."""


Vec3 = tuple[float, float, float]

#: Gusts of the ``wind`` scenario (a quadgen choice; the paper gives none): 2.5 m/s (about 2.5 sigma_u
#: of the default turbulence) towards east for 2 s in the first half of the circle, and 2 m/s towards
#: north for 1.5 s in its second half.
DEFAULT_GUSTS: Final[tuple[Gust, ...]] = (
    Gust(amplitude_mps=2.5, start_s=17.5, duration_s=2.0, direction_ned=(0.0, 1.0, 0.0)),
    Gust(amplitude_mps=2.0, start_s=27.5, duration_s=1.5, direction_ned=(1.0, 0.0, 0.0)),
)

#: Index of each randomisation factor in the per-vehicle episode draws.
_FACTOR: Final[dict[str, int]] = {
    "drag_xy": 0, "drag_z": 1, "rotor_inertia": 2, "mean_wind": 3, "w20": 4, "gust": 5,
    "sensor": 6, "gps": 7, "motor_tau_s": 8, "external_force": 9,
}
#: The magnitudes a per-vehicle factor scales (``randomize``, :class:`EpisodeOverrides`): rotor drag xy
#: and z, rotor inertia, mean wind, Dryden W20, gust amplitudes, sensor noise, GPS bias and walk, motor
#: time constant, external force.
FACTORS: Final[tuple[str, ...]] = tuple(_FACTOR)
@dataclass(frozen=True)
class EpisodeOverrides:
    """Per-vehicle values of one episode that replace the scenario's (domain randomisation).

    ``factors``: {name in :data:`FACTORS`: (N,) multiplier of that magnitude} (instead of the
    scenario's ``randomize`` factor; 0 switches a part off for that vehicle); ``mean_wind_ned`` (N, 3)
    the mean wind (m/s, NED; felt through the rotor drag, so the scenario must have ``drag``);
    ``wind_heading_rad`` (N,) the rotation of the gusts (and of the turbulence axes where there is no
    mean wind) about the down axis; ``motor_tau_s`` (N,) the motor time constant (s, 0 = no lag;
    instead of the scenario's or the vehicle's).  None keeps the scenario's."""

    factors: dict[str, np.ndarray] = field(default_factory=dict)
    mean_wind_ned: np.ndarray | None = None
    wind_heading_rad: np.ndarray | None = None
    motor_tau_s: np.ndarray | None = None

    def checked(self, n: int) -> EpisodeOverrides:
        """A copy with float arrays of the right shapes for ``n`` vehicles (ScenarioError otherwise)."""
        def arr(name: str, value: Any, shape: tuple[int, ...], nonneg: bool) -> np.ndarray:
            a = np.array(value, dtype=float)
            if a.shape != shape or not np.all(np.isfinite(a)) or (nonneg and np.any(a < 0)):
                raise ScenarioError(f"episode override '{name}' must be {'non-negative ' if nonneg else ''}finite "
                                    f"of shape {shape}, got {a.shape}")
            return a

        unknown = [k for k in self.factors if k not in _FACTOR]
        if unknown:
            raise ScenarioError(f"unknown factor {unknown[0]!r}; valid: {', '.join(_FACTOR)}")
        return EpisodeOverrides(
            factors={k: arr(k, v, (n,), True) for k, v in self.factors.items()},
            mean_wind_ned=None if self.mean_wind_ned is None else arr("mean_wind_ned", self.mean_wind_ned, (n, 3),
                                                                      False),
            wind_heading_rad=None if self.wind_heading_rad is None else arr("wind_heading_rad", self.wind_heading_rad,
                                                                            (n,), False),
            motor_tau_s=None if self.motor_tau_s is None else arr("motor_tau_s", self.motor_tau_s, (n,), True))


def _vec3(name: str, value: Any) -> Vec3:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise ScenarioError(f"'{name}' must be three numbers, got {value!r}") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ScenarioError(f"'{name}' must be three finite numbers, got {value!r}")
    return v  # type: ignore[return-value]


@dataclass(frozen=True)
class ScenarioConfig:
    """Which disturbances are on, and their magnitudes.  All off by default (the nominal case).

    Units SI; vectors NED; noise values are standard deviations.  ``randomize`` in [0, 1) turns on
    domain randomisation: each vehicle, at each reset, scales every magnitude by its own factor
    uniform in [1 - randomize, 1 + randomize]; ``random_wind_heading`` rotates the whole wind field
    (mean wind, turbulence axes, gusts) of each vehicle by its own uniform heading.

    ``motor_tau_s``: the motor time constant (s) the scenario flies instead of the vehicle's
    (``[vehicle] motor_tau_s`` of the parameters, eq M1); None (the default) keeps the vehicle's, 0
    flies without lag.  The former pair ``motor_lag`` (switch) and ``motor_tau`` (time constant) is
    still read, as keyword arguments and in scenario tables (old files, checkpoints): ``motor_lag =
    true`` gives ``motor_tau_s = motor_tau`` (default :data:`quadgen.sim.conditions.disturbances.MOTOR_TAU_S`),
    ``false`` gives 0; a ``motor_tau`` alone changes the time constant of a lag that is on.
    """

    name: str = "custom"
    # Linear rotor drag (acceleration per airspeed, 1/s) and the rotors' gyroscopic torque.
    drag: bool = False
    drag_xy: float = dist.ROTOR_DRAG_XY
    drag_z: float = dist.ROTOR_DRAG_Z
    gyro: bool = False
    rotor_inertia: float = dist.ROTOR_INERTIA
    # Wind = mean + Dryden turbulence + discrete gusts.  Acts through the rotor drag only.
    mean_wind: bool = False
    mean_wind_ned: Vec3 = (0.0, 3.0, 0.0)
    turbulence: bool = False
    w20: float = dist.W20_DEFAULT_MPS
    gust: bool = False
    gusts: tuple[Gust, ...] = DEFAULT_GUSTS
    # Measurement noise, GPS error.
    sensor_noise: bool = False
    pos_noise: Vec3 = dist.POS_NOISE_M
    vel_noise: Vec3 = dist.VEL_NOISE_MPS
    att_noise: Vec3 = dist.ATT_NOISE_RAD
    rate_noise: Vec3 = dist.RATE_NOISE_RPS
    estimate_corr_s: float = dist.ESTIMATE_CORR_S
    gps: bool = False
    gps_bias_std: Vec3 = dist.GPS_BIAS_STD_M
    gps_walk: Vec3 = dist.GPS_WALK_M_SQRT_S
    # PX4 sets the local origin at the estimated position on arming: the constant bias cancels
    # (dist.GpsError); false puts the take-off setpoint in true coordinates, off by the bias.
    gps_origin_at_arming: bool = True
    # The motor time constant (None: the vehicle's) and a constant external force on the airframe.
    motor_tau_s: float | None = None
    external_force: bool = False
    external_force_ned: Vec3 = (0.0, 0.0, 0.0)
    # Domain randomisation and the Dryden model's floors.
    randomize: float = 0.0
    random_wind_heading: bool = False
    min_airspeed: float = dist.DRYDEN_MIN_AIRSPEED_MPS
    min_altitude: float = dist.DRYDEN_MIN_ALTITUDE_M
    description: str = field(default="", compare=False)
    # The former names (read, never stored): see the class docstring.
    motor_lag: InitVar[bool | None] = None
    motor_tau: InitVar[float | None] = None

    def __post_init__(self, motor_lag: bool | None, motor_tau: float | None) -> None:
        self._legacy_motor(motor_lag, motor_tau)
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("bool", bool):
                if not isinstance(value, bool):
                    raise ScenarioError(f"'{f.name}' must be true or false, got {value!r}")
            elif f.type in ("float", float):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    raise ScenarioError(f"'{f.name}' must be a finite number, got {value!r}")
                object.__setattr__(self, f.name, float(value))
            elif f.type in ("Vec3", Vec3):
                object.__setattr__(self, f.name, _vec3(f.name, value))
        if not self.estimate_corr_s > 0:
            raise ScenarioError(f"'estimate_corr_s' must be positive, got {self.estimate_corr_s!r}")
        for n in ("drag_xy", "drag_z", "rotor_inertia", "w20"):
            if getattr(self, n) < 0:
                raise ScenarioError(f"'{n}' must not be negative, got {getattr(self, n)!r}")
        if self.motor_tau_s is not None:
            tau = self.motor_tau_s
            if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not (math.isfinite(tau) and tau >= 0):
                raise ScenarioError(f"'motor_tau_s' must be a finite number >= 0 (s; 0 = no motor lag), got {tau!r}")
            object.__setattr__(self, "motor_tau_s", float(tau))
        for n in ("pos_noise", "vel_noise", "att_noise", "rate_noise", "gps_bias_std", "gps_walk"):
            if any(v < 0 for v in getattr(self, n)):
                raise ScenarioError(f"'{n}' must not be negative, got {getattr(self, n)!r}")
        if not 0.0 <= self.randomize < 1.0:
            raise ScenarioError(f"'randomize' must be in [0, 1), got {self.randomize!r}")
        if not self.min_airspeed > 0:
            raise ScenarioError(f"'min_airspeed' must be positive, got {self.min_airspeed!r}")
        if not self.min_altitude > 0:
            raise ScenarioError(f"'min_altitude' must be positive, got {self.min_altitude!r}")
        gusts = tuple(self.gusts)
        if not all(isinstance(g, Gust) for g in gusts):
            raise ScenarioError("'gusts' must be a sequence of Gust")
        object.__setattr__(self, "gusts", gusts)
        if self.has_wind and not (self.drag and (self.drag_xy > 0 or self.drag_z > 0)):
            raise ScenarioError(
                f"scenario {self.name!r}: wind is on but rotor drag is off; the plant feels the wind only "
                "through the rotor drag (a = -R D R^T (v - wind)), so turn 'drag' on"
            )

    def _legacy_motor(self, motor_lag: bool | None, motor_tau: float | None) -> None:
        """``motor_tau_s`` from the former ``motor_lag`` / ``motor_tau`` (see the class docstring)."""
        if motor_lag is None and motor_tau is None:
            return
        if motor_lag is not None and not isinstance(motor_lag, bool):
            raise ScenarioError(f"'motor_lag' must be true or false, got {motor_lag!r}")
        if motor_lag is None:        # a time constant alone: the lag's, where the lag is on
            on = self.motor_tau_s is not None and not isinstance(self.motor_tau_s, bool) and self.motor_tau_s != 0
            if on:
                object.__setattr__(self, "motor_tau_s", motor_tau)
            return
        tau = dist.MOTOR_TAU_S if motor_tau is None else motor_tau
        object.__setattr__(self, "motor_tau_s", tau if motor_lag else 0.0)

    @property
    def has_wind(self) -> bool:
        """Any wind component on."""
        return self.mean_wind or self.turbulence or (self.gust and len(self.gusts) > 0)

    @property
    def is_nominal(self) -> bool:
        """Nothing on: the process returns constant zeros (and lag 1)."""
        return not (self.drag or self.gyro or self.has_wind or self.sensor_noise or self.gps
                    or (self.motor_tau_s or 0.0) > 0 or self.external_force)

    @property
    def is_random(self) -> bool:
        """Anything drawn per controller step (turbulence, sensor noise, GPS walk)."""
        return self.turbulence or self.sensor_noise or self.gps

    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with some fields changed (validated)."""
        try:
            return replace(self, **changes)
        except TypeError as exc:
            valid = ", ".join(f.name for f in fields(self))
            raise ScenarioError(f"{exc} (valid fields: {valid})") from None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (gusts as dicts), e.g. for run metadata."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: ScenarioConfig | None = None) -> ScenarioConfig:
        """``base`` (default: all off) with the keys of ``data`` replaced; gusts as dicts or Gust."""
        data = dict(data)
        if "gusts" in data:
            try:
                data["gusts"] = tuple(g if isinstance(g, Gust) else Gust(**g) for g in data["gusts"])
            except (TypeError, ValueError) as exc:
                raise ScenarioError(f"'gusts': {exc}") from None
        return (base or cls()).replace(**data)
