"""Smooth trajectory families: circles, figure-eights and random waypoint paths, C2 everywhere.

Each is a :class:`SmoothPathTrajectory`: take off from the ground at the origin, hover, fly a
horizontal path at constant altitude, hover at its end, land there; the phase durations and the
altitude default to the paper's task (``[trajectory]`` of the parameters: 10, 2.5, 20, 2.5, 10 s at
2 m, 45 s in all), so every family flies in one batch with the paper's task.  Unlike the paper's
circuit (whose velocity jumps at the corners, eqs 9-11 fly no feed-forward) every position and yaw
reference here is twice continuously differentiable, so the velocity and acceleration feed-forward
of ``reference_table(t, feedforward=True)`` (PX4's trajectory_setpoint) is meaningful:

- altitude: ``h s^3 (10 - 15 s + 6 s^2)`` over the take-off (and its mirror over the landing), whose
  first and second derivatives vanish at both ends;
- progress along the path: sigma(tau), tau = (t - t_path) / path_s, whose speed rises from 0 to a
  cruise value with a ``3 u^2 - 2 u^3`` ramp over ``ramp_s``, holds, and falls the same way, so the
  velocity and the acceleration are zero where the path meets the hovers;
- yaw: fixed (``yaw="fixed"``, ``yaw_rad``) or following the path (``yaw="path"``: the heading of the
  path's tangent, held at its start value before and its end value after the path).

Paths (horizontal, NED north/east, each starting at the origin, sigma in [0, 1]):

- :func:`circle_trajectory`: radius R, centre (0, R), entered heading north and turning clockwise
  seen from above (as the paper's circle), ``speed_mps`` the cruise speed;
- :func:`figure8_trajectory`: the lemniscate of Gerono x = a sin th, y = (a/2) sin 2th (a = length/2),
  ``loops`` times;
- :func:`random_waypoint_trajectory`: ``legs`` straight-line legs of random headings (turns of at most
  ``max_turn_deg``), joined by a natural cubic spline through the waypoints (C2) in chord length.

:data:`REGISTRY` is the one list of the families: each with its generator, its named trajectories
(``circle``, ``circle_heading``, ...), the one a study of one trajectory per family flies, and what a
randomised episode draws for it.  Every other list of their names derives from it; a new family is one
entry there (docs/architecture.md, "The four changes a newcomer makes most").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadgen.model.params import Trajectory as TrajectoryParams
from quadgen.model.params import load_params
from quadgen.sim.reference.angles import wrap
from quadgen.sim.reference.trajectory_base import Trajectory, TrajectoryError, as_times

__all__ = ["FAMILIES", "REGISTRY", "Family", "SmoothPathTrajectory", "circle_trajectory", "family_names",
           "figure8_trajectory", "named_family", "random_waypoint_trajectory"]

#: Perimeter of one loop of the lemniscate of Gerono with a = 1: integral of sqrt(cos^2 th + cos^2 2th).
GERONO_PERIMETER = 6.097223470104916
YAW_MODES = ("fixed", "path")
#: A path: sigma (n,) in [0, 1] -> (positions (n, 2), tangents d p / d sigma (n, 2)).
Path = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def smoothstep5(s: np.ndarray) -> np.ndarray:
    """``s^3 (10 - 15 s + 6 s^2)`` on [0, 1], 0 below and 1 above: C2, flat (first and second derivative 0)
    at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def progress(tau: np.ndarray, ramp: float) -> np.ndarray:
    """Progress sigma(tau) in [0, 1] for tau in [0, 1] with a cruise rate ``1 / (1 - ramp)`` and smooth
    ramps of length ``ramp`` (a fraction of the path, <= 1/2) at both ends: the rate is ``3 u^2 - 2 u^3``
    of the cruise over a ramp (C1), so sigma is C2 with sigma' = sigma'' = 0 at tau = 0 and 1."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    if ramp <= 0.0:
        return tau
    v = 1.0 / (1.0 - ramp)

    def rise(t: np.ndarray) -> np.ndarray:  # integral of v (3 u^2 - 2 u^3) over the first ramp
        u = t / ramp
        return v * ramp * (u ** 3 - 0.5 * u ** 4)

    mid = v * (0.5 * ramp + (tau - ramp))
    return np.where(tau < ramp, rise(tau), np.where(tau > 1.0 - ramp, 1.0 - rise(1.0 - tau), mid))


def _heading_table(path: Path, samples: int = 4001) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped tangent heading on a dense grid of sigma (the branch for :meth:`SmoothPathTrajectory._heading`)."""
    sigma = np.linspace(0.0, 1.0, samples)
    _, tangent = path(sigma)
    if np.min(np.hypot(tangent[:, 0], tangent[:, 1])) < 1e-9:
        raise TrajectoryError("the path's tangent vanishes: no heading to follow (use yaw='fixed')")
    return sigma, np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))


class SmoothPathTrajectory(Trajectory):
    """Take-off, hover, a horizontal path, hover, landing; C2 position and yaw (see the module docstring)."""

    def __init__(self, path: Path, *, takeoff_s: float = 10.0, hover1_s: float = 2.5, path_s: float = 20.0,
                 hover2_s: float = 2.5, landing_s: float = 10.0, altitude_m: float = 2.0, ramp_s: float = 2.5,
                 yaw: str = "fixed", yaw_rad: float = 0.0, name: str = "path", length_m: float | None = None) -> None:
        values = {"takeoff_s": takeoff_s, "hover1_s": hover1_s, "path_s": path_s, "hover2_s": hover2_s,
                  "landing_s": landing_s, "altitude_m": altitude_m, "ramp_s": ramp_s, "yaw_rad": yaw_rad}
        for key, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise TrajectoryError(f"'{key}' must be a finite number, got {value!r}")
        for key in ("takeoff_s", "path_s", "landing_s", "altitude_m"):
            if not values[key] > 0:
                raise TrajectoryError(f"'{key}' must be positive, got {values[key]!r}")
        for key in ("hover1_s", "hover2_s", "ramp_s"):
            if values[key] < 0:
                raise TrajectoryError(f"'{key}' must not be negative, got {values[key]!r}")
        if ramp_s > path_s / 2:
            raise TrajectoryError(f"'ramp_s' = {ramp_s!r} s is more than half the path ({path_s!r} s)")
        if yaw not in YAW_MODES:
            raise TrajectoryError(f"yaw must be one of {', '.join(YAW_MODES)}, got {yaw!r}")
        self._path = path
        self.takeoff_s, self.hover1_s, self.path_s = float(takeoff_s), float(hover1_s), float(path_s)
        self.hover2_s, self.landing_s, self.altitude_m = float(hover2_s), float(landing_s), float(altitude_m)
        self.ramp_s, self.yaw, self.yaw_rad, self.name = float(ramp_s), yaw, float(yaw_rad), name
        self.length_m = length_m
        self._t2 = self.takeoff_s + self.hover1_s
        self._t3 = self._t2 + self.path_s
        self._t4 = self._t3 + self.hover2_s
        self._t5 = self._t4 + self.landing_s
        self._table = _heading_table(path) if yaw == "path" else None

    @property
    def duration(self) -> float:
        return self._t5

    @property
    def cruise_speed(self) -> float | None:
        """Mean speed (m/s) along the path between the ramps, where the path's length is known."""
        return None if self.length_m is None else self.length_m / (self.path_s - self.ramp_s)

    def sigma(self, t: np.ndarray) -> np.ndarray:
        """Progress along the path (0 before it, 1 after) at times ``t``."""
        return progress((np.asarray(t, dtype=float) - self._t2) / self.path_s, self.ramp_s / self.path_s)

    def _heading(self, sigma: np.ndarray, tangent: np.ndarray) -> np.ndarray:
        """The exact tangent heading on the continuous branch of the dense table (within pi of it)."""
        grid, table = self._table  # type: ignore[misc]
        ref = np.interp(sigma, grid, table)
        raw = np.arctan2(tangent[:, 1], tangent[:, 0])
        return ref + wrap(raw - ref)

    def reference(self, t: np.ndarray) -> np.ndarray:
        tt = np.clip(as_times(t), 0.0, self._t5)
        sigma = self.sigma(tt)
        pos, tangent = self._path(sigma)
        h = self.altitude_m
        climb = smoothstep5(tt / self.takeoff_s)
        descend = smoothstep5((tt - self._t4) / self.landing_s)
        out = np.empty((tt.size, 4))
        out[:, 0:2] = pos
        out[:, 2] = 0.0 - h * np.where(tt <= self._t4, climb, 1.0 - descend)
        out[:, 3] = self._heading(sigma, tangent) if self._table is not None else self.yaw_rad
        return out

    def __repr__(self) -> str:
        return (f"SmoothPathTrajectory({self.name}, path {self.path_s:g} s, duration {self.duration:g} s, "
                f"yaw {self.yaw})")


def _phases(params: TrajectoryParams | None) -> dict[str, float]:
    """Phase durations and altitude of the paper's task (default parameters if None)."""
    if params is None:
        params = load_params().trajectory
    return {"takeoff_s": params.takeoff_s, "hover1_s": params.hover1_s, "path_s": params.circle_s,
            "hover2_s": params.hover2_s, "landing_s": params.landing_s, "altitude_m": params.altitude_m}


def _ramp(phases: dict[str, float]) -> float:
    return min(2.5, phases["path_s"] / 4.0)


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise TrajectoryError(f"'{name}' must be a positive number, got {value!r}")
    return float(value)


def circle_trajectory(radius_m: float = 7.25, speed_mps: float | None = None, turns: float | None = None,
                      yaw: str = "fixed", params: TrajectoryParams | None = None,
                      **phases: Any) -> SmoothPathTrajectory:
    """A circle of ``radius_m`` (centre (0, R), entered heading north, clockwise from above) flown ``turns``
    times, or at the cruise speed ``speed_mps`` (default: one turn)."""
    R = _positive("radius_m", radius_m)
    ph = {**_phases(params), **phases}
    ramp = ph.pop("ramp_s", _ramp(ph))
    if speed_mps is not None and turns is not None:
        raise TrajectoryError("give speed_mps or turns, not both")
    n = (1.0 if turns is None else _positive("turns", turns)) if speed_mps is None else \
        _positive("speed_mps", speed_mps) * (ph["path_s"] - ramp) / (2 * math.pi * R)

    def path(sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = 2 * math.pi * n * sigma
        c, s = np.cos(th), np.sin(th)
        return np.stack([R * s, R * (1.0 - c)], axis=1), np.stack([c, s], axis=1) * (2 * math.pi * n * R)

    return SmoothPathTrajectory(path, ramp_s=ramp, yaw=yaw, name=f"circle R={R:g} m, {n:.3g} turns",
                                length_m=2 * math.pi * n * R, **ph)


def figure8_trajectory(length_m: float = 6.0, speed_mps: float | None = None, loops: float | None = None,
                       yaw: str = "fixed", params: TrajectoryParams | None = None,
                      **phases: Any) -> SmoothPathTrajectory:
    """A figure-eight (Gerono's lemniscate) ``length_m`` long (north-south) and half as wide, flown
    ``loops`` times or at the mean cruise speed ``speed_mps`` (default: 2 loops)."""
    a = _positive("length_m", length_m) / 2.0
    ph = {**_phases(params), **phases}
    ramp = ph.pop("ramp_s", _ramp(ph))
    if speed_mps is not None and loops is not None:
        raise TrajectoryError("give speed_mps or loops, not both")
    n = (2.0 if loops is None else _positive("loops", loops)) if speed_mps is None else \
        _positive("speed_mps", speed_mps) * (ph["path_s"] - ramp) / (a * GERONO_PERIMETER)

    def path(sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = 2 * math.pi * n * sigma
        pos = np.stack([a * np.sin(th), 0.5 * a * np.sin(2 * th)], axis=1)
        return pos, np.stack([a * np.cos(th), a * np.cos(2 * th)], axis=1) * (2 * math.pi * n)

    return SmoothPathTrajectory(path, ramp_s=ramp, yaw=yaw, name=f"figure-eight {2 * a:g} m, {n:.3g} loops",
                                length_m=n * a * GERONO_PERIMETER, **ph)


def waypoint_path(points: np.ndarray) -> tuple[Path, float]:
    """A C2 path through ``points`` (K + 1, 2) (a natural cubic spline in normalised chord length) and
    its chord length (m)."""
    from scipy.interpolate import CubicSpline

    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2 or not np.all(np.isfinite(pts)):
        raise TrajectoryError(f"waypoints must be at least two finite (north, east) pairs, got shape {pts.shape}")
    chords = np.hypot(*np.diff(pts, axis=0).T)
    if np.any(chords <= 0):
        raise TrajectoryError("two consecutive waypoints coincide")
    knots = np.concatenate([[0.0], np.cumsum(chords)]) / chords.sum()
    spline = CubicSpline(knots, pts, bc_type="natural")
    deriv = spline.derivative()

    def path(sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return spline(sigma), deriv(sigma)

    return path, float(chords.sum())


def random_waypoint_trajectory(seed: int = 0, legs: int = 5, speed_mps: float = 2.0, max_turn_deg: float = 90.0,
                               yaw: str = "fixed", params: TrajectoryParams | None = None,
                               **phases: Any) -> SmoothPathTrajectory:
    """``legs`` legs of equal length from the origin, the first heading uniform, each next one turned by a
    uniform angle in +-``max_turn_deg`` (``numpy.random.default_rng(seed)``), the total length what the
    cruise speed ``speed_mps`` covers between the ramps; a C2 spline through the waypoints."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TrajectoryError(f"'seed' must be a whole number >= 0, got {seed!r}")
    if isinstance(legs, bool) or not isinstance(legs, (int, np.integer)) or legs < 1:
        raise TrajectoryError(f"'legs' must be a whole number >= 1, got {legs!r}")
    ph = {**_phases(params), **phases}
    ramp = ph.pop("ramp_s", _ramp(ph))
    leg = _positive("speed_mps", speed_mps) * (ph["path_s"] - ramp) / legs
    rng = np.random.default_rng(int(seed))
    heading = rng.uniform(-math.pi, math.pi)
    turns = rng.uniform(-1.0, 1.0, legs - 1) * math.radians(_positive("max_turn_deg", max_turn_deg))
    headings = heading + np.concatenate([[0.0], np.cumsum(turns)])
    steps = leg * np.stack([np.cos(headings), np.sin(headings)], axis=1)
    path, length = waypoint_path(np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)]))
    return SmoothPathTrajectory(path, ramp_s=ramp, yaw=yaw, name=f"waypoints seed {seed}, {legs} legs",
                                length_m=length, **ph)


#: The uniform in [0, 1) of a named draw of one vehicle's episode (quadgen.sim.learning.randomize: ``"radius"``,
#: ``"size"``, ``"legs"``, ``"seed"``, ...).
Uniform = Callable[[str], float]


def _scaled(u: float, bounds: Any) -> float:
    """``u`` in [0, 1) mapped uniformly onto ``[low, high]``."""
    return float(bounds[0] + (bounds[1] - bounds[0]) * u)


def _draw_circle(u: Uniform, ranges: Any) -> dict[str, Any]:
    return {"radius_m": _scaled(u("radius"), ranges.radius_m)}


def _draw_figure8(u: Uniform, ranges: Any) -> dict[str, Any]:
    return {"length_m": _scaled(u("size"), ranges.size_m)}


def _draw_waypoints(u: Uniform, ranges: Any) -> dict[str, Any]:
    lo, hi = int(ranges.legs[0]), int(ranges.legs[1])
    return {"legs": lo + min(int(u("legs") * (hi - lo + 1)), hi - lo), "seed": int(u("seed") * 2**31)}


@dataclass(frozen=True)
class Family:
    """One smooth family: its generator, its named trajectories and what a randomised episode draws.

    - ``generator(params=..., yaw=..., speed_mps=..., **drawn)`` builds one of the family (the paper's
      phases from ``params``, a :class:`quadgen.model.params.Trajectory`);
    - ``named``: the named trajectories it offers (``quadgen simulate --trajectory NAME``), each the
      generator's keywords besides ``params``;
    - ``representative``: the one of them a study that flies one trajectory per family flies (the
      robustness matrix, :data:`quadgen.robustness.matrix.TRAJECTORIES`);
    - ``draw(u, ranges)``: the keywords of the family's own shape that a vehicle draws per episode
      (quadgen.sim.learning.randomize; ``u(name)`` the episode's uniform of that name, ``ranges`` the
      ``[randomize]`` table's ``[low, high]`` ranges by key); yaw and speed are drawn for every family.
    """

    generator: Callable[..., SmoothPathTrajectory]
    named: Mapping[str, Mapping[str, Any]]
    representative: str
    draw: Callable[[Uniform, Any], dict[str, Any]]


#: The smooth families by name: the one list of them (docs/architecture.md, "Registries").  The named
#: trajectories (:data:`FAMILIES`, ``get_trajectory``), the families a vehicle may draw
#: (``quadgen.sim.learning.randomize.FAMILIES``) and the robustness matrix's trajectories are derived from it.
REGISTRY: dict[str, Family] = {
    "circle": Family(circle_trajectory, {"circle": {}, "circle_heading": {"yaw": "path"}}, "circle_heading",
                     _draw_circle),
    "figure8": Family(figure8_trajectory, {"figure8": {}, "figure8_heading": {"yaw": "path"}}, "figure8",
                      _draw_figure8),
    "waypoints": Family(random_waypoint_trajectory, {"waypoints": {}}, "waypoints", _draw_waypoints),
}


def _named(family: Family, keywords: Mapping[str, Any]) -> Callable[[TrajectoryParams | None], SmoothPathTrajectory]:
    def make(p: TrajectoryParams | None) -> SmoothPathTrajectory:
        return family.generator(params=p, **keywords)

    return make


#: Named trajectories of the families (``quadgen simulate --trajectory NAME``), the paper's phases:
#: derived from :data:`REGISTRY`.
FAMILIES: dict[str, Callable[[TrajectoryParams | None], SmoothPathTrajectory]] = {
    name: _named(family, keywords) for family in REGISTRY.values() for name, keywords in family.named.items()}


def family_names() -> tuple[str, ...]:
    """Names of :data:`FAMILIES`."""
    return tuple(FAMILIES)


def named_family(name: str, params: TrajectoryParams | None = None) -> SmoothPathTrajectory:
    """A named family trajectory with the paper's phase durations and altitude from ``params``."""
    return FAMILIES[name](params if isinstance(params, TrajectoryParams) else None)
