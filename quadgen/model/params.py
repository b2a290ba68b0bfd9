"""Typed, validated parameters: vehicle (table 3), gains (table 4), rates and the task (section 5).

``load_params(path=None)`` reads the shipped TOML (the paper's values) or a user file that overrides
any subset of it.  Every check names the offending field and value.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.data import artefacts
from quadgen.model import layout
from quadgen.model.motor import MOTOR_TAU_MAX_S


class ParamsError(ValueError):
    """A parameter file is malformed or physically impossible."""


@dataclass(frozen=True)
class MassDistribution:
    """Table 3 mass-distribution data (kept for reference; the inertia is given directly)."""

    m_prop: float
    m_m: float
    m_cg: float
    r_cg: float
    h_cg: float
    r_m: float
    h_m: float
    r: float


@dataclass(frozen=True)
class Vehicle:
    """Table 3: rigid body, arm, motor and propeller constants; ``motor_tau_s`` the first-order motor
    time constant of eq (M1) (s, 0 = no lag; not in the paper), which a scenario or a plant file may
    override for a flight."""

    m: float
    l: float
    Ixx: float
    Iyy: float
    Izz: float
    Tmax: float
    max_torque: float
    k_motor: float
    cD_cL: float
    b: float
    motor_tau_s: float
    g: float
    quadratic_pwm: bool
    mass_distribution: MassDistribution

    @property
    def inertia(self) -> np.ndarray:
        """Diagonal inertia matrix I (kg m^2)."""
        return np.diag([self.Ixx, self.Iyy, self.Izz])


@dataclass(frozen=True)
class Gains:
    """Table 4: outer (z, xy) and inner (phi-theta, psi) loop gains."""

    kP1_z: float
    kP2_z: float
    kP1_xy: float
    kP2_xy: float
    kD_xy: float
    kP1_att: float
    kP1_psi: float
    kP2_att: float
    kP2_psi: float
    kD_att: float
    kI_z: float
    kI_xy: float

    def to_vector(self) -> np.ndarray:
        """Gains in the order of :data:`quadgen.model.layout.GAINS`."""
        return np.array([getattr(self, n) for n in layout.GAINS], dtype=float)

    def tuned(self) -> np.ndarray:
        """The five gains the agent rescales, in action order."""
        return np.array([getattr(self, n) for n in layout.TUNED_GAINS], dtype=float)


@dataclass(frozen=True)
class Controller:
    """Controller rate, derivative filter and reference limits."""

    rate_hz: float
    derivative_filter_N: float
    tilt_max_deg: float
    vel_max_xy_mps: float
    vel_max_up_mps: float
    vel_max_down_mps: float
    integral_max_xy_mps2: float
    integral_max_z_mps2: float
    brake_acc_xy_mps2: float

    @property
    def dt(self) -> float:
        """Controller period (s)."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class Agent:
    """Agent period Ts and the gain-law range a of eq (22)."""

    period_s: float
    gain_law_a: float


@dataclass(frozen=True)
class Simulation:
    """Plant integration settings."""

    rk4_substeps: int


@dataclass(frozen=True)
class Trajectory:
    """Phase durations and dimensions of the section-5 task."""

    takeoff_s: float
    hover1_s: float
    circle_s: float
    hover2_s: float
    landing_s: float
    altitude_m: float
    radius_m: float

    @property
    def duration_s(self) -> float:
        """Total flight time (s)."""
        return self.takeoff_s + self.hover1_s + self.circle_s + self.hover2_s + self.landing_s


@dataclass(frozen=True)
class Params:
    """Everything the model needs, validated."""

    vehicle: Vehicle
    gains: Gains
    controller: Controller
    agent: Agent
    simulation: Simulation
    trajectory: Trajectory
    source: str = field(default="<defaults>", compare=False)

    @property
    def steps_per_agent(self) -> int:
        """Controller steps per agent step (20 by default)."""
        return int(round(self.agent.period_s * self.controller.rate_hz))

    @property
    def episode_steps(self) -> int:
        """Agent steps in one flight of the section-5 task (900 by default)."""
        return int(round(self.trajectory.duration_s / self.agent.period_s))

    def to_vector(self) -> np.ndarray:
        """Model constants P in the order of :data:`quadgen.model.layout.PARAMS`."""
        v, c = self.vehicle, self.controller
        values = {
            "m": v.m, "l": v.l, "Ixx": v.Ixx, "Iyy": v.Iyy, "Izz": v.Izz, "Tmax": v.Tmax,
            "cD_cL": v.cD_cL, "b": v.b, "g": v.g, "N": c.derivative_filter_N, "dt": c.dt,
            "tilt_max": math.radians(c.tilt_max_deg), "quadratic_pwm": float(v.quadratic_pwm),
            "vel_max_xy": c.vel_max_xy_mps, "vel_max_up": c.vel_max_up_mps, "vel_max_down": c.vel_max_down_mps,
            "int_max_xy": c.integral_max_xy_mps2, "int_max_z": c.integral_max_z_mps2,
            "acc_brake_xy": c.brake_acc_xy_mps2,
        }
        return np.array([values[n] for n in layout.PARAMS], dtype=float)


_SECTIONS: dict[str, type] = {
    "vehicle": Vehicle, "gains": Gains, "controller": Controller, "agent": Agent,
    "simulation": Simulation, "trajectory": Trajectory,
}


def _default_dict() -> dict[str, Any]:
    text = resources.files("quadgen.data").joinpath(artefacts.DEFAULT_PARAMS).read_text()
    return tomllib.loads(text)


def _merge(base: dict[str, Any], override: dict[str, Any], where: str = "") -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        name = f"{where}{key}"
        if key not in base:
            valid = ", ".join(sorted(base))
            raise ParamsError(f"unknown key '{name}' (valid keys here: {valid})")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise ParamsError(f"'{name}' must be a table, got {value!r}")
            out[key] = _merge(base[key], value, f"{name}.")
        else:
            out[key] = value
    return out


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        name = f"{where}.{f.name}"
        value = data[f.name]
        if f.name == "mass_distribution":
            kwargs[f.name] = _build(MassDistribution, value, name)
            continue
        if f.type in ("bool", bool):
            if not isinstance(value, bool):
                raise ParamsError(f"'{name}' must be true or false, got {value!r}")
        elif f.type in ("int", int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParamsError(f"'{name}' must be an integer, got {value!r}")
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamsError(f"'{name}' must be a number, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                raise ParamsError(f"'{name}' must be finite, got {value!r}")
        kwargs[f.name] = value
    return cls(**kwargs)


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ParamsError(f"'{name}' must be positive, got {value!r}")


def _validate(p: Params) -> None:
    v = p.vehicle
    for n in ("m", "l", "Tmax", "max_torque", "k_motor", "cD_cL", "b", "g"):
        _positive(f"vehicle.{n}", getattr(v, n))
    for n in ("Ixx", "Iyy", "Izz"):
        if not getattr(v, n) > 0:
            raise ParamsError(
                f"inertia is not positive definite: 'vehicle.{n}' = {getattr(v, n)!r} must be positive"
            )
    if not 0.0 <= v.motor_tau_s <= MOTOR_TAU_MAX_S:
        raise ParamsError(f"'vehicle.motor_tau_s' must be in [0, {MOTOR_TAU_MAX_S:g}] s (0 = no motor lag), "
                          f"got {v.motor_tau_s!r}")
    # A diagonal inertia of a rigid body also obeys the triangle inequality.
    ixx, iyy, izz = v.Ixx, v.Iyy, v.Izz
    if ixx + iyy < izz or iyy + izz < ixx or izz + ixx < iyy:
        raise ParamsError(
            f"inertia (Ixx, Iyy, Izz) = ({ixx}, {iyy}, {izz}) violates the triangle inequality of a rigid body"
        )
    if not 4.0 * v.Tmax > v.m * v.g:
        raise ParamsError(
            f"'vehicle.Tmax' = {v.Tmax!r}: 4*Tmax = {4 * v.Tmax:.4g} N must exceed the weight m*g = "
            f"{v.m * v.g:.4g} N"
        )
    for n in layout.GAINS:
        if n in layout.INTEGRAL_GAINS:
            if not getattr(p.gains, n) >= 0:
                raise ParamsError(f"'gains.{n}' must be zero or positive, got {getattr(p.gains, n)!r}")
        else:
            _positive(f"gains.{n}", getattr(p.gains, n))
    c = p.controller
    _positive("controller.rate_hz", c.rate_hz)
    _positive("controller.derivative_filter_N", c.derivative_filter_N)
    if not 0.0 < c.tilt_max_deg < 90.0:
        raise ParamsError(f"'controller.tilt_max_deg' must be in (0, 90), got {c.tilt_max_deg!r}")
    for n in ("vel_max_xy_mps", "vel_max_up_mps", "vel_max_down_mps", "integral_max_xy_mps2",
              "integral_max_z_mps2", "brake_acc_xy_mps2"):
        _positive(f"controller.{n}", getattr(c, n))
    a = p.agent
    _positive("agent.period_s", a.period_s)
    if not 0.0 <= a.gain_law_a < 1.0:
        raise ParamsError(f"'agent.gain_law_a' must be in [0, 1) so gains stay positive, got {a.gain_law_a!r}")
    ratio = a.period_s * c.rate_hz
    if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
        raise ParamsError(
            f"'controller.rate_hz' = {c.rate_hz!r} does not divide 'agent.period_s' = {a.period_s!r}: "
            f"the agent period must be a whole number of controller periods (got {ratio:.6g})"
        )
    if p.simulation.rk4_substeps < 1:
        raise ParamsError(f"'simulation.rk4_substeps' must be at least 1, got {p.simulation.rk4_substeps!r}")
    t = p.trajectory
    for n in ("takeoff_s", "circle_s", "landing_s", "altitude_m"):
        _positive(f"trajectory.{n}", getattr(t, n))
    for n in ("hover1_s", "hover2_s", "radius_m"):
        if getattr(t, n) < 0:
            raise ParamsError(f"'trajectory.{n}' must not be negative, got {getattr(t, n)!r}")
    steps = t.duration_s / a.period_s
    if abs(steps - round(steps)) > 1e-6:
        raise ParamsError(
            f"trajectory duration {t.duration_s!r} s is not a whole number of agent periods ({a.period_s} s)"
        )


def params_from_dict(data: dict[str, Any], source: str = "<dict>") -> Params:
    """Defaults overridden by ``data`` (same layout as the TOML file), validated."""
    merged = _merge(_default_dict(), data)
    sections = {name: _build(cls, merged[name], name) for name, cls in _SECTIONS.items()}
    params = Params(**sections, source=source)
    _validate(params)
    return params


def read_toml(path: str | Path, what: str = "parameter file", error: type[Exception] = ParamsError) -> dict[str, Any]:
    """A TOML file as a dict; ``error`` (naming ``what`` and the path) when missing or malformed."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{what} not found: {path}") from None
    except IsADirectoryError:
        raise error(f"{what} {path}: is a folder, not a file") from None
    except OSError as exc:  # unreadable: permissions, an I/O error
        raise error(f"{what} {path}: cannot be read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def load_params(path: str | Path | None = None) -> Params:
    """Load the shipped defaults, or a TOML file that overrides any subset of them."""
    if path is None:
        return params_from_dict({}, source="<defaults>")
    path = Path(path)
    data = read_toml(path)
    try:
        return params_from_dict(data, source=str(path))
    except ParamsError as exc:
        raise ParamsError(f"{path}: {exc}") from None


#: The named controllers (docs/controller.md, "The two named controllers"): one law, two parameter
#: sets.  ``paper`` is the defaults (the reproduction); the others are files under
#: quadgen/data/controllers/ that override them.  DEPLOYED is the one the PX4 module ships with.
CONTROLLERS: tuple[str, ...] = ("paper", "cascade")
DEPLOYED: str = "cascade"


def controller_file(name: str) -> Path | None:
    """The parameter file of a named controller (None for ``paper``, the defaults)."""
    if name not in CONTROLLERS:
        raise ParamsError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    if name == "paper":
        return None
    return Path(str(resources.files("quadgen.data").joinpath(f"{artefacts.CONTROLLERS}/{name}.toml")))


def load_controller(name: str, vehicle: Vehicle | None = None) -> Params:
    """The parameters of a named controller (the defaults with its file over them), told ``vehicle``
    (e.g. an identified one's) instead of the defaults' vehicle when given."""
    path = controller_file(name)
    out = load_params(path)
    return out if vehicle is None else replace(out, vehicle=vehicle)
