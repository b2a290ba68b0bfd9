"""Domain randomisation: each vehicle of the vector environment draws its own conditions per episode.

The ``[randomize]`` table of a training configuration (:class:`RandomizeConfig`) says what is drawn;
every key is optional and a key left out is not randomised (an empty table trains exactly as without
one).  Every range is ``[low, high]`` and drawn uniformly, independently per vehicle and episode::

    [randomize]
    scenario = "outdoor"            # the disturbances that exist, with their nominal magnitudes (a name,
                                    # a scenario file or a table of its keys; default: the run's scenario)
    part_probability = 0.5          # each disturbance part of that scenario is on with this probability
    magnitude = [0.5, 1.5]          # factor on each magnitude of a part that is on (drag, rotor inertia,
                                    # W20, gust amplitudes, sensor noise, GPS bias and walk, external force)
    wind_speed_mps = [0.0, 6.0]     # mean wind speed (turns the mean wind and the rotor drag on)
    wind_towards_deg = [0.0, 360.0] # direction it blows towards (gusts and turbulence axes turn with it)
    motor_tau_s = [0.0, 0.05]       # motor time constant, s (replaces the vehicle's and the scenario's; 0 = none)
    mass = [-0.2, 0.2]              # plant mass relative to the controller's model (+-20 %)
    inertia = [-0.3, 0.3]           # plant Ixx, Iyy, Izz (one factor) relative to the model (+-30 %)
    trajectories = ["paper", "circle", "figure8", "waypoints"]   # families, drawn with equal probability
    yaw_follows_path = 0.5          # probability that a circle, figure-eight or waypoint path turns the yaw
    radius_m = [2.0, 8.0]           # circle radius
    speed_mps = [0.5, 3.0]          # cruise speed of a circle, figure-eight or waypoint path
    size_m = [3.0, 8.0]             # figure-eight length
    legs = [3, 6]                   # legs of a waypoint path (whole numbers); headings random, seed drawn
    conditions = ["none", "weak_motor", "payload_pickup"]   # conditions that change in flight
                                    # (quadgen/data/conditions/, or "none"), one per episode in turn

Conditions that change in flight (docs/adaptation.md): episode e (all vehicles of the vector
environment together) flies ``conditions[e % len(conditions)]``; each vehicle draws that condition's
change times, factors and motor from its seed (quadgen.sim.conditions.changes.draw), on top of
everything else drawn.

Wind parts (mean wind, turbulence, gusts) that are on turn the rotor drag on for that vehicle (the
plant feels wind only through it).  The vehicle's mass and inertia go into a per-vehicle plant P
(:meth:`quadgen.sim.engine.flight.BatchedFlight.set_plant`): the controller keeps the model's.

Trajectories: one :class:`~quadgen.sim.engine.flight.BatchedFlight` flies one trajectory, so the vehicles'
references are a per-vehicle table (:meth:`~quadgen.sim.engine.flight.BatchedFlight.set_reference_table`)
rebuilt at each reset, every family on the paper's phases (45 s: take-off, hover, 20 s of path, hover,
landing), so that all vehicles end their episode together as the next-step autoreset requires.  The
families are those of quadgen.sim.reference.trajectory_families.REGISTRY: each entry's generator builds the
vehicle's trajectory and its ``draw`` says which of the ranges above shape it (``radius_m``,
``size_m``, ``legs``); yaw and speed are drawn for every family.

Draws.  Vehicle i's draws are a pure function of its seed (the environment's per-vehicle episode seed)
through its own generator (``SeedSequence(seed, spawn_key=(RANDOMIZE_KEY,))``, apart from the
disturbance streams), a fixed number of uniforms per episode whatever the table says, so changing one
key leaves the other draws alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Final

import numpy as np

from quadgen.model import layout
from quadgen.sim.conditions.changes import Condition, ConditionError, condition_names, get_condition
from quadgen.sim.conditions.scenario_config import FACTORS, EpisodeOverrides, ScenarioConfig, ScenarioError
from quadgen.sim.conditions.scenario_files import scenario_from_table
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.reference import trajectory_families as tf
from quadgen.sim.reference.trajectory_base import TrajectoryError

__all__ = ["FAMILIES", "PARTS", "RANDOMIZE_KEY", "Draw", "DomainRandomizer", "RandomizeConfig",
           "randomize_from_dict"]

#: Spawn key of the randomisation generator (the disturbance process uses 1-4).
RANDOMIZE_KEY: Final[int] = 7
#: Trajectory families a vehicle may draw: the run's own trajectory and the smooth families of
#: quadgen.sim.reference.trajectory_families.REGISTRY.
FAMILIES: Final[tuple[str, ...]] = ("paper", *tf.REGISTRY)
#: Disturbance parts of a scenario (switches of ScenarioConfig; ``motor_lag``: a motor time constant
#: above 0, the scenario's or the vehicle's) and the factors of their magnitudes.
PARTS: Final[dict[str, tuple[str, ...]]] = {
    "drag": ("drag_xy", "drag_z"), "gyro": ("rotor_inertia",), "mean_wind": ("mean_wind",),
    "turbulence": ("w20",), "gust": ("gust",), "sensor_noise": ("sensor",), "gps": ("gps",),
    "motor_lag": ("motor_tau_s",), "external_force": ("external_force",),
}
_WIND_PARTS = ("mean_wind", "turbulence", "gust")
_RANGES = ("magnitude", "wind_speed_mps", "wind_towards_deg", "motor_tau_s", "mass", "inertia", "radius_m",
           "speed_mps", "size_m", "legs")
# Uniform draws per vehicle and episode, by use (fixed, whatever the configuration).
_U_PART, _U_FACTOR = 0, len(PARTS)
_U = {name: _U_FACTOR + len(FACTORS) + i for i, name in enumerate(
    ("wind_speed", "wind_towards", "motor_tau_s", "mass", "inertia", "family", "yaw", "radius", "speed", "size",
     "legs", "seed"))}
_N_U: Final[int] = max(_U.values()) + 1

Range = tuple[float, float]


class RandomizeError(ScenarioError):
    """A [randomize] table is malformed or out of range (its messages name the key)."""


def _range(key: str, value: Any, low: float | None = None, high: float | None = None,
           integer: bool = False) -> Range:
    ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(
        not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in value)
    if not ok:
        raise RandomizeError(f"'randomize.{key}' must be [low, high] (two finite numbers), got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if lo > hi:
        raise RandomizeError(f"'randomize.{key}' = {list(value)}: low is above high")
    if integer and not (lo == int(lo) and hi == int(hi)):
        raise RandomizeError(f"'randomize.{key}' must be whole numbers, got {list(value)}")
    if low is not None and lo < low:
        raise RandomizeError(f"'randomize.{key}' = {list(value)}: must not go below {low:g}")
    if high is not None and hi > high:
        raise RandomizeError(f"'randomize.{key}' = {list(value)}: must not go above {high:g}")
    return (lo, hi)


def _probability(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise RandomizeError(f"'randomize.{key}' must be a probability in [0, 1], got {value!r}")
    return float(value)


@dataclass(frozen=True)
class RandomizeConfig:
    """What each vehicle draws per episode (see the module docstring; None / empty = not randomised)."""

    scenario: ScenarioConfig | None = None
    part_probability: float = 1.0
    magnitude: Range | None = None
    wind_speed_mps: Range | None = None
    wind_towards_deg: Range | None = None
    motor_tau_s: Range | None = None
    mass: Range | None = None
    inertia: Range | None = None
    trajectories: tuple[str, ...] = ()
    yaw_follows_path: float = 0.0
    radius_m: Range = (2.0, 8.0)
    speed_mps: Range = (0.5, 3.0)
    size_m: Range = (3.0, 8.0)
    legs: Range = (3.0, 6.0)
    conditions: tuple[str, ...] = ()
    given: frozenset[str] = field(default=frozenset(), compare=False)

    @property
    def active(self) -> bool:
        """Anything drawn at all (an empty table: nothing, the run is the unrandomised one)."""
        return bool(self.given)

    @property
    def randomizes_trajectory(self) -> bool:
        return bool(self.trajectories) and self.trajectories != ("paper",)

    def to_dict(self) -> dict[str, Any]:
        """The table as given, normalised (ranges as lists, the scenario as the full table of its keys):
        what a checkpoint records and :func:`randomize_from_dict` reads back to an equal config."""
        out: dict[str, Any] = {}
        for name in sorted(self.given):
            value = getattr(self, name)
            if name == "scenario":
                out[name] = _scenario_table(value)
            elif isinstance(value, tuple):
                out[name] = list(value)
            else:
                out[name] = value
        return out


def _scenario_table(cfg: ScenarioConfig) -> dict[str, Any]:
    table: dict[str, Any] = {}
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if value is None:            # motor_tau_s unset (the vehicle's): no key, as in a scenario file
            continue
        if f.name == "gusts":
            table[f.name] = [{"amplitude_mps": g.amplitude_mps, "start_s": g.start_s, "duration_s": g.duration_s,
                              "direction_ned": list(g.direction_ned)} for g in value]
        else:
            table[f.name] = list(value) if isinstance(value, tuple) else value
    return table


def randomize_from_dict(data: Any) -> RandomizeConfig:
    """A validated :class:`RandomizeConfig` from a ``[randomize]`` table (RandomizeError naming the key)."""
    if data is None:
        return RandomizeConfig()
    if not isinstance(data, dict):
        raise RandomizeError(f"'randomize' must be a table, got {data!r}")
    keys = [f.name for f in fields(RandomizeConfig) if f.name != "given"]
    unknown = [k for k in data if k not in keys]
    if unknown:
        raise RandomizeError(f"unknown key 'randomize.{unknown[0]}' (valid keys: {', '.join(keys)})")
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key == "scenario":
            values[key] = _base_scenario(value)
        elif key in ("part_probability", "yaw_follows_path"):
            values[key] = _probability(key, value)
        elif key == "conditions":
            values[key] = _conditions(value)
        elif key == "trajectories":
            if not isinstance(value, (list, tuple)) or not value or not all(isinstance(v, str) for v in value):
                raise RandomizeError(f"'randomize.trajectories' must be a list of names ({', '.join(FAMILIES)}), "
                                     f"got {value!r}")
            bad = [v for v in value if v not in FAMILIES]
            if bad:
                raise RandomizeError(f"'randomize.trajectories': unknown family {bad[0]!r} (valid: "
                                     f"{', '.join(FAMILIES)})")
            values[key] = tuple(value)
        else:
            bounds = {"magnitude": (0.0, None), "wind_speed_mps": (0.0, None), "motor_tau_s": (0.0, None),
                      "mass": (-0.9, None), "inertia": (-0.9, None), "radius_m": (0.1, None),
                      "speed_mps": (0.05, None), "size_m": (0.5, None), "legs": (1.0, 50.0),
                      "wind_towards_deg": (None, None)}[key]
            values[key] = _range(key, value, *bounds, integer=key == "legs")
    return RandomizeConfig(**values, given=frozenset(data))


#: The entry of ``randomize.conditions`` for an episode in which nothing changes.
NO_CHANGE: Final[str] = "none"


def _conditions(value: Any) -> tuple[str, ...]:
    """The names of ``randomize.conditions``: shipped conditions (or condition files) and "none", each
    loaded once here so that a bad one is refused before training starts."""
    if not isinstance(value, (list, tuple)) or not value or not all(isinstance(v, str) for v in value):
        raise RandomizeError(f"'randomize.conditions' must be a list of condition names ({', '.join(condition_names())}"
                             f" or {NO_CHANGE!r}), got {value!r}")
    for name in value:
        if name != NO_CHANGE:
            try:
                get_condition(name)
            except ConditionError as exc:
                raise RandomizeError(f"'randomize.conditions': {exc}") from None
    return tuple(value)


def _base_scenario(value: Any) -> ScenarioConfig:
    if isinstance(value, ScenarioConfig):
        return value
    if isinstance(value, str):
        return get_scenario(value)
    if isinstance(value, dict):
        return scenario_from_table(value, default_name="randomized", source="'randomize.scenario'")
    raise RandomizeError(f"'randomize.scenario' must be a scenario name, a scenario file or a table, got {value!r}")


def _kw(what: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in what.items() if k != "family"}


def _uniform(u: np.ndarray, r: Range) -> np.ndarray:
    return r[0] + (r[1] - r[0]) * u


@dataclass
class Draw:
    """One episode's conditions of N vehicles (everything per vehicle; see :class:`DomainRandomizer`)."""

    overrides: EpisodeOverrides
    wind_speed_mps: np.ndarray | None
    wind_towards_deg: np.ndarray | None
    motor_tau_s: np.ndarray | None
    mass_factor: np.ndarray
    inertia_factor: np.ndarray
    parts_on: dict[str, np.ndarray]
    families: list[str]
    trajectories: list[Any]
    trajectory_params: list[dict[str, Any]]
    plant_P: np.ndarray | None
    reference_table: np.ndarray | None


class DomainRandomizer:
    """Draws :class:`Draw` for the vehicles of a flight (``draw(seeds)``) and applies it (``apply``)."""

    def __init__(self, config: RandomizeConfig, params: Any, scenario: ScenarioConfig, trajectory: Any,
                 plant_P: np.ndarray | None = None, vehicle_motor_tau_s: float | None = None) -> None:
        self.config = config
        self.params = params
        #: The flown vehicle's motor time constant where the scenario sets none (default: the model's).
        self.vehicle_motor_tau_s = float(params.vehicle.motor_tau_s if vehicle_motor_tau_s is None
                                         else vehicle_motor_tau_s)
        self.base = config.scenario if config.scenario is not None else scenario
        self.scenario = self._process_scenario(self.base)
        self.trajectory = trajectory
        self.model_P = np.asarray(params.to_vector(), dtype=float)
        self.fixed_plant_P = None if plant_P is None else np.asarray(plant_P, dtype=float)
        self.plant_P = self.model_P if plant_P is None else self.fixed_plant_P
        self.dt = params.controller.dt
        self.steps = int(round(trajectory.duration / params.agent.period_s)) * params.steps_per_agent
        if config.randomizes_trajectory and abs(tf.circle_trajectory(params=params.trajectory).duration
                                                 - trajectory.duration) > 1e-9:
            raise RandomizeError(f"'randomize.trajectories': the families fly the paper's phases "
                                 f"({params.trajectory.duration_s:g} s) but the run's trajectory lasts "
                                 f"{trajectory.duration:g} s")
        self._t = np.arange(self.steps + 1) * self.dt
        self._base_table: np.ndarray | None = None
        self._conditions: dict[str, Condition] = {}
        w = np.asarray(self.base.mean_wind_ned, dtype=float)
        self._base_heading = math.atan2(w[1], w[0]) if self.base.mean_wind and np.hypot(w[0], w[1]) > 0 else 0.0

    def condition(self, episode: int) -> Condition | None:
        """The condition episode ``episode`` flies (``randomize.conditions`` in turn; None: no change)."""
        names = self.config.conditions
        if not names or names[episode % len(names)] == NO_CHANGE:
            return None
        return self._conditions.setdefault(names[episode % len(names)], get_condition(names[episode % len(names)]))

    def _process_scenario(self, base: ScenarioConfig) -> ScenarioConfig:
        """The scenario the disturbance process runs: the base, with the parts the draws may need on."""
        c = self.config
        changes: dict[str, Any] = {"name": f"{base.name}+randomized", "randomize": 0.0, "random_wind_heading": False}
        if c.wind_speed_mps is not None:
            changes.update(mean_wind=True, drag=True)
        return base.replace(**changes)

    def _present(self, part: str) -> bool:
        """Whether the base scenario has ``part`` (the motor lag: a time constant above 0, the
        scenario's or else the flown vehicle's)."""
        if part == "motor_lag":
            tau = self.base.motor_tau_s
            return (self.vehicle_motor_tau_s if tau is None else tau) > 0
        return bool(getattr(self.base, part))

    def draw(self, seeds: Sequence[int], tables: bool = True) -> Draw:
        """The conditions of one episode for vehicles with these (per-vehicle episode) seeds (``tables``:
        also the per-vehicle reference table, else only the trajectories)."""
        c, base = self.config, self.base
        seeds = [int(s) for s in seeds]
        n = len(seeds)
        u = np.empty((n, _N_U))
        for i, s in enumerate(seeds):
            g = np.random.Generator(np.random.PCG64(np.random.SeedSequence(s, spawn_key=(RANDOMIZE_KEY,))))
            u[i] = g.random(_N_U)
        # Disturbance parts: on with part_probability where the base has them; magnitudes times a factor.
        parts_on = {p: (u[:, _U_PART + j] < c.part_probability) & self._present(p) for j, p in enumerate(PARTS)}
        wind_on = np.any([parts_on[p] for p in _WIND_PARTS], axis=0) | (c.wind_speed_mps is not None)
        parts_on["drag"] = parts_on["drag"] | (wind_on & bool(self.scenario.drag))
        factors: dict[str, np.ndarray] = {}
        for part, names in PARTS.items():
            for name in names:
                k = _U_FACTOR + FACTORS.index(name)
                scale = _uniform(u[:, k], c.magnitude) if c.magnitude is not None else np.ones(n)
                if part == "drag":
                    scale = np.where(parts_on["drag"] & ~np.asarray(base.drag), 1.0, scale)  # drag put on for wind
                # Off: factor 0, but a lag the scenario lacks is the flown vehicle's own: left alone.
                off = 1.0 if part == "motor_lag" and not self._present(part) else 0.0
                factors[name] = np.where(parts_on[part], scale, off)
        speed = towards = heading = mean_wind = tau = None
        if c.wind_speed_mps is not None:
            speed = _uniform(u[:, _U["wind_speed"]], c.wind_speed_mps)
            towards = (_uniform(u[:, _U["wind_towards"]], c.wind_towards_deg) if c.wind_towards_deg is not None
                       else np.full(n, math.degrees(self._base_heading)))
            rad = np.radians(towards)
            mean_wind = np.stack([speed * np.cos(rad), speed * np.sin(rad), np.zeros(n)], axis=1)
            heading = rad - self._base_heading
        elif c.wind_towards_deg is not None:
            towards = _uniform(u[:, _U["wind_towards"]], c.wind_towards_deg)
            heading = np.radians(towards) - self._base_heading
        if c.motor_tau_s is not None:
            tau = _uniform(u[:, _U["motor_tau_s"]], c.motor_tau_s)
        overrides = EpisodeOverrides(factors=factors, mean_wind_ned=mean_wind, wind_heading_rad=heading,
                                     motor_tau_s=tau)
        mass = 1.0 + (_uniform(u[:, _U["mass"]], c.mass) if c.mass is not None else np.zeros(n))
        inertia = 1.0 + (_uniform(u[:, _U["inertia"]], c.inertia) if c.inertia is not None else np.zeros(n))
        plant_P = None
        if c.mass is not None or c.inertia is not None:
            plant_P = np.tile(self.plant_P, (n, 1))
            plant_P[:, layout.PARAMS.index("m")] *= mass
            for name in ("Ixx", "Iyy", "Izz"):
                plant_P[:, layout.PARAMS.index(name)] *= inertia
        trajectories, described, table = self._trajectories(u, tables)
        return Draw(overrides=overrides, wind_speed_mps=speed, wind_towards_deg=towards, motor_tau_s=tau,
                    mass_factor=mass, inertia_factor=inertia, parts_on=parts_on,
                    families=[d["family"] for d in described], trajectories=trajectories,
                    trajectory_params=described, plant_P=plant_P, reference_table=table)

    def _trajectories(self, u: np.ndarray, tables: bool) -> tuple[list[Any], list[dict[str, Any]], np.ndarray | None]:
        c, n = self.config, u.shape[0]
        if not c.randomizes_trajectory:
            return [self.trajectory] * n, [{"family": "paper"}] * n, None
        names = c.trajectories
        if self._base_table is None and tables:
            self._base_table = self.trajectory.reference_table(self._t)
        table = np.empty((self._t.size, n, layout.N_REF)) if tables else None
        trajectories, described = [], []
        phases = self.params.trajectory
        for i in range(n):
            family = names[min(int(u[i, _U["family"]] * len(names)), len(names) - 1)]
            what: dict[str, Any] = {"family": family}
            smooth = tf.REGISTRY.get(family)
            if smooth is None:  # "paper": the run's own trajectory
                traj = self.trajectory
            else:
                what["yaw"] = "path" if u[i, _U["yaw"]] < c.yaw_follows_path else "fixed"
                what["speed_mps"] = float(_uniform(u[i, _U["speed"]], c.speed_mps))
                what.update(smooth.draw(lambda name, row=u[i]: row[_U[name]], c))
                try:
                    traj = smooth.generator(params=phases, **_kw(what))
                except TrajectoryError:  # a tangent that vanishes has no heading: the yaw stays fixed
                    if what["yaw"] != "path":
                        raise
                    what["yaw"] = "fixed"
                    traj = smooth.generator(params=phases, **_kw(what))
            if table is not None:
                table[:, i, :] = self._base_table if smooth is None else traj.reference_table(self._t)
            trajectories.append(traj)
            described.append(what)
        return trajectories, described, table

    def apply(self, flight: Any, draw: Draw, seeds: Sequence[int]) -> Any:
        """Reset ``flight`` (a BatchedFlight built on :attr:`scenario`) for this episode: its references,
        plant P and disturbance magnitudes from ``draw``; returns the reset's AgentStepResult."""
        if draw.reference_table is not None:
            flight.set_reference_table(draw.reference_table)
        flight.set_plant(draw.plant_P if draw.plant_P is not None else self.fixed_plant_P)
        return flight.reset(list(seeds), draw.overrides)
