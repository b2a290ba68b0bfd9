"""Reference trajectories: position (NED) and yaw as functions of time.

Every trajectory is a :class:`~quadgen.sim.reference.trajectory_base.Trajectory`: a ``duration`` (s) and
``reference(t)`` returning an ``(len(t), 4)`` array ``[x_r, y_r, z_r, psi_r]`` in the layout
:data:`quadgen.model.layout.REF`.
Positions are NED (docs/spec.md section 1): z points down, so an altitude h above the ground is ``z_r = -h``.
Outside ``[0, duration]`` the reference is held at its end values.

Built in (:func:`get_trajectory`):

- ``paper`` (the default): the 45 s task of docs/spec.md section 4 / section 5 of the paper, take-off ramp,
  hover, one lap of a circle entered tangentially from the hover point, hover, landing ramp.
- ``helix``: the climbing circle of the authors' earlier paper (Sonmez et al. 2024), with the
  documented defaults of :class:`HelixParams` (the paper gives none).
- ``circle``, ``circle_heading`` (yaw following the path), ``figure8``, ``figure8_heading``,
  ``waypoints``: the smooth (C2) families of :mod:`quadgen.sim.reference.trajectory_families` with the paper's
  phase durations (generators with parameters: radius, speed, size, loops, random waypoints).

User trajectories: :class:`CsvTrajectory` (a CSV of ``t, x, y, z, yaw``) and
:class:`CallableTrajectory` (a Python function of time).
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from quadgen.model.params import Trajectory as TrajectoryParams
from quadgen.model.params import load_params
from quadgen.sim.reference.trajectory_base import Trajectory, TrajectoryError, as_times
from quadgen.sim.reference.trajectory_families import FAMILIES, named_family

__all__ = [
    "CallableTrajectory",
    "CircuitTrajectory",
    "CsvTrajectory",
    "HelixParams",
    "MAX_DURATION_S",
    "check_duration",
    "get_trajectory",
    "helix_trajectory",
    "paper_trajectory",
    "trajectory_names",
]


# --------------------------------------------------------------------------------------------------
# Take-off, hover, circle or helix, hover, landing
# --------------------------------------------------------------------------------------------------


class CircuitTrajectory(Trajectory):
    """Take-off ramp, hover, ``turns`` laps of a circle (climbing for a helix), hover, landing ramp.

    Start and end on the ground at the origin.  The ramps are straight lines, linear in time (docs/spec.md
    section 4: "straight-line take-off and landing ramps").  The circle of radius ``radius_m`` has its
    centre at (0, R) (north, east), so it passes through the hover point above the origin and the
    vehicle leaves that point tangentially, heading north, at the constant speed
    ``2 pi R turns / circle_s``, turning clockwise seen from above (towards east, positive yaw in
    NED).  The altitude rises linearly from ``altitude_m`` to ``end_altitude_m`` over the circle
    (equal for the paper's flat circle).  The velocity jumps at the corners into and out of the
    circle: those are the paper's error spikes at 12.5 s and 32.5 s.  The ramps, linear in time,
    also step the vertical velocity by altitude/takeoff_s (0.2 m/s for the paper's task) at their
    ends (0, 10, 35 and 45 s).  psi_r = 0 throughout.
    """

    def __init__(
        self,
        takeoff_s: float,
        hover1_s: float,
        circle_s: float,
        hover2_s: float,
        landing_s: float,
        altitude_m: float,
        radius_m: float,
        end_altitude_m: float | None = None,
        turns: float = 1.0,
    ) -> None:
        end_altitude_m = altitude_m if end_altitude_m is None else end_altitude_m
        values = {
            "takeoff_s": takeoff_s, "hover1_s": hover1_s, "circle_s": circle_s, "hover2_s": hover2_s,
            "landing_s": landing_s, "altitude_m": altitude_m, "radius_m": radius_m,
            "end_altitude_m": end_altitude_m, "turns": turns,
        }
        for name, value in values.items():
            if not math.isfinite(float(value)):
                raise TrajectoryError(f"'{name}' must be finite, got {value!r}")
        for name in ("takeoff_s", "circle_s", "landing_s", "altitude_m", "end_altitude_m"):
            if not values[name] > 0:
                raise TrajectoryError(f"'{name}' must be positive, got {values[name]!r}")
        for name in ("hover1_s", "hover2_s", "radius_m", "turns"):
            if values[name] < 0:
                raise TrajectoryError(f"'{name}' must not be negative, got {values[name]!r}")
        self.takeoff_s = float(takeoff_s)
        self.hover1_s = float(hover1_s)
        self.circle_s = float(circle_s)
        self.hover2_s = float(hover2_s)
        self.landing_s = float(landing_s)
        self.altitude_m = float(altitude_m)
        self.end_altitude_m = float(end_altitude_m)
        self.radius_m = float(radius_m)
        self.turns = float(turns)
        self._t1 = self.takeoff_s
        self._t2 = self._t1 + self.hover1_s
        self._t3 = self._t2 + self.circle_s
        self._t4 = self._t3 + self.hover2_s
        self._t5 = self._t4 + self.landing_s

    @property
    def duration(self) -> float:
        return self._t5

    @property
    def phase_times(self) -> tuple[float, float, float, float, float]:
        """Ends of take-off, first hover, circle, second hover and landing (s)."""
        return (self._t1, self._t2, self._t3, self._t4, self._t5)

    @property
    def corner_times(self) -> tuple[float, float]:
        """Times of the corners into and out of the circle (12.5 s and 32.5 s for the paper)."""
        return (self._t2, self._t3)

    @property
    def circle_speed(self) -> float:
        """Horizontal speed on the circle (m/s)."""
        return 2.0 * math.pi * self.radius_m * self.turns / self.circle_s

    def reference(self, t: np.ndarray) -> np.ndarray:
        tt = np.clip(as_times(t), 0.0, self._t5)
        h0, h1 = self.altitude_m, self.end_altitude_m
        frac = np.clip((tt - self._t2) / self.circle_s, 0.0, 1.0)
        altitude = np.where(
            tt < self._t1,
            h0 * tt / self._t1,
            np.where(
                tt <= self._t4,
                h0 + (h1 - h0) * frac,
                h1 * (self._t5 - tt) / self.landing_s,
            ),
        )
        angle = 2.0 * math.pi * self.turns * frac
        out = np.empty((tt.size, 4))
        out[:, 0] = self.radius_m * np.sin(angle)
        out[:, 1] = self.radius_m * (1.0 - np.cos(angle))
        out[:, 2] = 0.0 - altitude  # NED; "0.0 -" avoids -0.0 on the ground
        out[:, 3] = 0.0
        return out

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(takeoff_s={self.takeoff_s}, hover1_s={self.hover1_s}, "
            f"circle_s={self.circle_s}, hover2_s={self.hover2_s}, landing_s={self.landing_s}, "
            f"altitude_m={self.altitude_m}, radius_m={self.radius_m}, "
            f"end_altitude_m={self.end_altitude_m}, turns={self.turns})"
        )


def paper_trajectory(params: TrajectoryParams | None = None) -> CircuitTrajectory:
    """The section-5 task from ``params`` (defaults: :func:`quadgen.model.params.load_params`)."""
    if params is None:
        params = load_params().trajectory
    return CircuitTrajectory(
        takeoff_s=params.takeoff_s, hover1_s=params.hover1_s, circle_s=params.circle_s,
        hover2_s=params.hover2_s, landing_s=params.landing_s, altitude_m=params.altitude_m,
        radius_m=params.radius_m,
    )


@dataclass(frozen=True)
class HelixParams:
    """The helix of the earlier paper (Sonmez et al. 2024), which prints no dimensions.

    Defaults (quadgen's choice): take off to 1 m in 5 s, hover 2.5 s, two turns of radius 2 m while
    climbing from 1 m to 3 m over 40 s, hover 2.5 s at 3 m, land in 10 s: 60 s in all, 1200 agent
    steps at Ts = 0.05 s.  The helix is entered tangentially from the hover point, as the circle.
    """

    takeoff_s: float = 5.0
    hover1_s: float = 2.5
    helix_s: float = 40.0
    hover2_s: float = 2.5
    landing_s: float = 10.0
    start_altitude_m: float = 1.0
    end_altitude_m: float = 3.0
    radius_m: float = 2.0
    turns: float = 2.0

    @property
    def duration_s(self) -> float:
        """Total flight time (s)."""
        return self.takeoff_s + self.hover1_s + self.helix_s + self.hover2_s + self.landing_s


def helix_trajectory(params: HelixParams | None = None) -> CircuitTrajectory:
    """The climbing helix from ``params`` (defaults: :class:`HelixParams`)."""
    p = HelixParams() if params is None else params
    return CircuitTrajectory(
        takeoff_s=p.takeoff_s, hover1_s=p.hover1_s, circle_s=p.helix_s, hover2_s=p.hover2_s,
        landing_s=p.landing_s, altitude_m=p.start_altitude_m, radius_m=p.radius_m,
        end_altitude_m=p.end_altitude_m, turns=p.turns,
    )


#: Longest trajectory a command flies (s): an hour, beyond any battery of a vehicle of this class.
MAX_DURATION_S = 3600.0
_PROGRESS_BYTES = 64 << 20


def _skipped(fields: list[str]) -> bool:
    """A blank line or a comment (first field starting with '#')."""
    return not fields or all(not f.strip() for f in fields) or fields[0].lstrip().startswith("#")


def _lines(f: Any, size: int, name: str) -> Any:
    """The file's lines, with a progress bar on stderr for a large file."""
    if size < _PROGRESS_BYTES:
        for line in f:  # not ``yield from f``: closing this generator would close the file
            yield line
        return

    with tqdm(total=size, unit="B", unit_scale=True, desc=f"reading {name}", leave=False) as bar:
        chunk = 0
        for line in f:
            chunk += len(line)
            if chunk >= 1 << 20:
                bar.update(chunk)
                chunk = 0
            yield line


def _header(lines: Any, name: str) -> tuple[int, list[int], int]:
    """Read up to the header row; (its line, the file column of each of CSV_COLUMNS, number of columns)."""
    header_line, header = 0, None
    for header_line, line in enumerate(lines, start=1):  # noqa: B007 (the line number is used after the loop)
        fields = next(csv.reader([line]), [])
        if not _skipped(fields):
            header = [h.strip() for h in fields]
            break
    if header is None:
        raise TrajectoryError(f"empty file: expected a header row {','.join(CSV_COLUMNS)}", 1, name)
    names = [h.lower() for h in header]
    try:
        [float(h) for h in names]
    except ValueError:
        pass
    else:
        raise TrajectoryError(
            f"the first row is numeric: a header row naming the columns ({','.join(CSV_COLUMNS)}) "
            "is required", header_line, name,
        )
    seen: set[str] = set()
    for h in names:
        if h in seen:
            raise TrajectoryError(f"column '{h}' appears twice in the header", header_line, name)
        seen.add(h)
    missing = [c for c in CSV_COLUMNS if c not in seen]
    if missing:
        raise TrajectoryError(
            f"missing required column(s) {', '.join(repr(c) for c in missing)}; the header has "
            f"{', '.join(repr(h) for h in names)}",
            header_line, name,
        )
    extra = [h for h in names if h not in CSV_COLUMNS]
    if extra:
        raise TrajectoryError(
            f"unknown column(s) {', '.join(repr(h) for h in extra)}; the columns are exactly "
            f"{', '.join(CSV_COLUMNS)}",
            header_line, name,
        )
    return header_line, [names.index(c) for c in CSV_COLUMNS], len(names)


def _fast_csv(f: Any, size: int, name: str) -> np.ndarray | None:
    """All samples (n, 5) in CSV_COLUMNS order when the file keeps every rule, else None (the header's
    errors are raised here with their line; the rows' are found by :func:`_checked_csv`)."""
    lines = iter(_lines(f, size, name))
    _, order, width = _header(lines, name)
    rows = (line for line in lines if line.strip() and not line.lstrip().startswith("#")
            and line.replace(",", "").strip())
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": a rule of its own below
            raw = np.loadtxt(rows, delimiter=",", comments=None, ndmin=2, dtype=float)
    except ValueError:
        return None
    if raw.shape[0] < 2 or raw.shape[1] != width:
        return None
    data = raw[:, order]
    t = data[:, 0]
    if not (np.all(np.isfinite(data)) and t[0] == 0.0 and np.all(np.diff(t) > 0)
            and np.all(data[:, 3] <= 0.0) and t[-1] <= MAX_DURATION_S):
        return None
    return data


def _checked_csv(f: Any, size: int, name: str) -> np.ndarray:
    """The samples read row by row; the first broken rule is raised with its line number."""
    lines = iter(_lines(f, size, name))
    header_line, order, width = _header(lines, name)
    values: list[list[float]] = []
    prev_t, prev_line, last = 0.0, header_line, header_line
    for lineno, line in enumerate(lines, start=header_line + 1):
        fields = [v.strip() for v in next(csv.reader([line]), [])]
        if _skipped(fields):
            continue
        last = lineno
        if len(fields) != width:
            raise TrajectoryError(f"expected {width} values, got {len(fields)}", lineno, name)
        row = []
        for j, col in enumerate(order):
            raw = fields[col]
            try:
                value = float(raw)
            except ValueError:
                raise TrajectoryError(f"column '{CSV_COLUMNS[j]}': {raw!r} is not a number", lineno, name) from None
            if not math.isfinite(value):
                raise TrajectoryError(f"column '{CSV_COLUMNS[j]}': {raw!r} is not finite", lineno, name)
            row.append(value)
        t, z = row[0], row[3]
        if not values and t != 0.0:
            raise TrajectoryError(
                f"the first time must be 0 (the flight starts at t = 0), got {fields[order[0]]}", lineno, name)
        if values and not t > prev_t:
            raise TrajectoryError(
                f"time {t!r} is not after the previous time {prev_t!r} (line {prev_line}); times must be "
                "strictly increasing", lineno, name)
        if z > 0.0:
            raise TrajectoryError(
                f"z = {fields[order[3]]} m is below the ground: positions are NED, z points down, so an "
                "altitude of h m is z = -h (the ground is z = 0)", lineno, name)
        if t > MAX_DURATION_S:
            raise TrajectoryError(
                f"time {fields[order[0]]} s is beyond the longest flight quadgen flies ({MAX_DURATION_S:g} s, "
                "an hour); split the trajectory into shorter flights", lineno, name)
        values.append(row)
        prev_t, prev_line = t, lineno
    if len(values) < 2:
        raise TrajectoryError(f"need at least 2 data rows after the header, found {len(values)}", last, name)
    return np.asarray(values, dtype=float)


def check_duration(trajectory: Trajectory, agent_period_s: float, source: str | None = None) -> None:
    """TrajectoryError unless ``trajectory`` lasts at least one agent step and at most MAX_DURATION_S."""
    d = float(trajectory.duration)
    where = f"{source}: " if source else ""
    if not d >= agent_period_s:
        raise TrajectoryError(f"{where}the trajectory lasts {d:g} s, shorter than one agent step "
                              f"({agent_period_s:g} s): there is nothing to fly")
    if d > MAX_DURATION_S:
        raise TrajectoryError(f"{where}the trajectory lasts {d:g} s, longer than the longest flight quadgen "
                              f"flies ({MAX_DURATION_S:g} s, an hour)")


# --------------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------------

CSV_COLUMNS: tuple[str, ...] = ("t", "x", "y", "z", "yaw")


class CsvTrajectory(Trajectory):
    """Piecewise-linear interpolation of samples ``t, x, y, z, yaw``, held at the ends.

    Positions are NED in metres (z down: an altitude of 2 m is z = -2), yaw in radians.  The yaw
    column is unwrapped on load so that interpolating across +-pi takes the short way round (the
    reference may leave (-pi, pi]; the controller wraps the yaw error).
    """

    def __init__(self, t: np.ndarray, values: np.ndarray, source: str = "<arrays>") -> None:
        t = np.asarray(t, dtype=float)
        values = np.asarray(values, dtype=float)
        if t.ndim != 1 or values.shape != (t.size, 4):
            raise TrajectoryError(
                f"expected t of shape (n,) and values of shape (n, 4), got {t.shape} and {values.shape}"
            )
        if t.size < 2:
            raise TrajectoryError(f"need at least 2 samples, got {t.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(values))):
            raise TrajectoryError("samples must be finite")
        if t[0] != 0.0:
            raise TrajectoryError(f"the first time must be 0, got {t[0]!r}")
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise TrajectoryError(f"times must be strictly increasing: t[{i}] = {t[i]!r} <= {t[i - 1]!r}")
        self._t = t.copy()
        self._values = values.copy()
        self._values[:, 3] = np.unwrap(self._values[:, 3])
        self.source = source

    @property
    def duration(self) -> float:
        return float(self._t[-1])

    @property
    def times(self) -> np.ndarray:
        """The sample times (s), a copy."""
        return self._t.copy()

    def reference(self, t: np.ndarray) -> np.ndarray:
        tt = as_times(t)
        out = np.empty((tt.size, 4))
        for j in range(4):
            out[:, j] = np.interp(tt, self._t, self._values[:, j])
        return out

    @classmethod
    def from_file(cls, path: str | Path) -> CsvTrajectory:
        """Read a CSV file: a header row naming the columns, then one sample per row.

        Rules (each violation raises :class:`TrajectoryError` with the 1-based line number, the
        header counting as line 1):

        - The header names exactly the columns ``t, x, y, z, yaw`` in any order (case and
          surrounding spaces ignored).  A missing column is named; an extra column is refused
          (rather than silently ignored, so that a misspelt column cannot pass unnoticed).
        - Every value is a finite number; the first time is 0 (the flight starts at t = 0);
          times strictly increase; at least 2 data rows.
        - No position below the ground: z <= 0 (NED, z points down: an altitude of 2 m is z = -2).
        - No time beyond :data:`MAX_DURATION_S` (an hour: longer than any battery of this class of
          vehicle lasts, and hours of simulation in one command).
        - Blank lines and lines starting with ``#`` are skipped (they still count for line numbers).

        A file is parsed by numpy in one pass (a 200 MB file in about 2 s, with a progress bar on
        stderr above 64 MB); only a file that breaks a rule is read again row by row to name the line.
        """
        path = Path(path)
        name = str(path)
        try:
            size = path.stat().st_size
            f = open(path, encoding="utf-8-sig", newline="")  # noqa: SIM115 (closed below)
        except FileNotFoundError:
            raise TrajectoryError("file not found", path=name) from None
        except IsADirectoryError:
            raise TrajectoryError("is a folder, not a CSV file", path=name) from None
        except OSError as exc:
            raise TrajectoryError(f"cannot be read: {exc.strerror or exc}", path=name) from None
        try:
            with f:
                data = _fast_csv(f, size, name)
                if data is None:
                    f.seek(0)
                    data = _checked_csv(f, size, name)
        except UnicodeDecodeError as exc:
            raise TrajectoryError(f"not a UTF-8 text file ({exc.reason})", path=name) from None
        except OSError as exc:
            raise TrajectoryError(f"cannot be read: {exc.strerror or exc}", path=name) from None
        return cls(data[:, 0], data[:, 1:], source=name)

    def __repr__(self) -> str:
        return f"CsvTrajectory({self.source!r}, {self._t.size} samples, duration={self.duration})"


# --------------------------------------------------------------------------------------------------
# Python function
# --------------------------------------------------------------------------------------------------


class CallableTrajectory(Trajectory):
    """A trajectory from a Python function ``fn(t) -> (x, y, z, yaw)`` (NED, m and rad).

    ``fn`` may be vectorised (given a 1-D array of times it returns four arrays, or scalars that
    broadcast, or an ``(n, 4)`` array) or scalar (given a float it returns four numbers).  Which one
    is detected once, at construction, by probing ``fn`` at three times; a scalar function is called
    in a Python loop.  Every output is checked for shape and finiteness; a failure names the time.
    """

    def __init__(self, fn: Callable[[Any], Any], duration: float) -> None:
        if not callable(fn):
            raise TrajectoryError(f"fn must be callable, got {type(fn).__name__}")
        if not (math.isfinite(duration) and duration > 0):
            raise TrajectoryError(f"duration must be positive and finite, got {duration!r}")
        self._fn = fn
        self._duration = float(duration)
        probe = np.array([0.0, 0.5 * duration, duration])
        # "rows": fn returns an (n, 4) array; "components": four arrays/scalars; "scalar": per time.
        self._mode = "components"
        try:
            out = fn(probe)
            if isinstance(out, np.ndarray) and out.shape == (probe.size, 4):
                self._mode = "rows"
            self._call_vector(probe)
        except Exception:  # noqa: BLE001 - any failure of the vector call means "try scalar"
            self._mode = "scalar"
            self._call_scalar(probe)

    @property
    def duration(self) -> float:
        return self._duration

    def _call_vector(self, t: np.ndarray) -> np.ndarray:
        out = self._fn(t)
        n = t.size
        if self._mode == "rows":
            arr = np.asarray(out, dtype=float)
            if arr.shape != (n, 4):
                raise TrajectoryError(f"fn(t) returned shape {arr.shape}, expected ({n}, 4)")
            arr = arr.copy()
        else:
            parts = list(out)
            if len(parts) != 4:
                raise TrajectoryError(f"fn(t) must return 4 components (x, y, z, yaw), got {len(parts)}")
            arr = np.empty((n, 4))
            for j, part in enumerate(parts):
                p = np.asarray(part, dtype=float)
                if p.ndim > 1 or (p.ndim == 1 and p.size not in (1, n)):
                    raise TrajectoryError(
                        f"component {j} of fn(t) has shape {p.shape}, expected ({n},) or a scalar"
                    )
                arr[:, j] = p.reshape(-1) if p.ndim else p
        self._check_finite(t, arr)
        return arr

    def _call_scalar(self, t: np.ndarray) -> np.ndarray:
        arr = np.empty((t.size, 4))
        for i, ti in enumerate(t):
            try:
                value = np.asarray(self._fn(float(ti)), dtype=float).reshape(-1)
            except TrajectoryError:
                raise
            except Exception as exc:
                raise TrajectoryError(f"fn({float(ti)!r}) failed: {exc}") from exc
            if value.size != 4:
                raise TrajectoryError(
                    f"fn({float(ti)!r}) must return 4 numbers (x, y, z, yaw), got {value.size}"
                )
            arr[i] = value
        self._check_finite(t, arr)
        return arr

    @staticmethod
    def _check_finite(t: np.ndarray, arr: np.ndarray) -> None:
        bad = ~np.all(np.isfinite(arr), axis=1)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise TrajectoryError(f"fn returned a non-finite value at t = {float(t[i])!r}: {arr[i].tolist()}")

    def reference(self, t: np.ndarray) -> np.ndarray:
        tt = np.clip(as_times(t), 0.0, self._duration)
        if self._mode != "scalar":
            return self._call_vector(tt)
        return self._call_scalar(tt)

    def __repr__(self) -> str:
        name = getattr(self._fn, "__name__", "fn")
        return f"CallableTrajectory({name}, duration={self._duration}, mode={self._mode!r})"


# --------------------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------------------

_BUILTIN: dict[str, Callable[[Any], Trajectory]] = {
    "paper": lambda p: paper_trajectory(p if isinstance(p, TrajectoryParams) else None),
    "helix": lambda p: helix_trajectory(p if isinstance(p, HelixParams) else None),
}


def _family(name: str) -> Callable[[Any], Trajectory]:
    def make(p: Any) -> Trajectory:
        return named_family(name, p)

    return make


#: The named trajectories of the smooth families (quadgen.sim.reference.trajectory_families.FAMILIES, derived from
#: its REGISTRY).
_BUILTIN.update({name: _family(name) for name in FAMILIES})


def trajectory_names() -> tuple[str, ...]:
    """Names accepted by :func:`get_trajectory`."""
    return tuple(sorted(_BUILTIN))


def get_trajectory(
    name: str = "paper", params_trajectory: TrajectoryParams | HelixParams | None = None
) -> Trajectory:
    """A built-in trajectory by name, or a CSV file by path (a name ending in ``.csv``).

    ``paper`` takes its dimensions from ``params_trajectory`` (a :class:`quadgen.model.params.Trajectory`,
    default: the shipped parameters).  ``helix`` takes a :class:`HelixParams` (any other
    ``params_trajectory`` is ignored, so a caller may always pass ``params.trajectory``).
    """
    if not isinstance(name, str):
        raise TrajectoryError(f"trajectory name must be a string, got {type(name).__name__}")
    key = name.strip().lower()
    if key in _BUILTIN:
        return _BUILTIN[key](params_trajectory)
    if key.endswith(".csv"):
        return CsvTrajectory.from_file(name)
    raise TrajectoryError(
        f"unknown trajectory {name!r}: valid names are {', '.join(trajectory_names())} "
        "(or a path to a .csv file with columns t, x, y, z, yaw)"
    )
