"""Conditions that change during a flight: a payload picked up or dropped, battery sag, a motor lag
that grows (a hot ESC).  The data of a *condition file* (``quadgen/data/conditions/*.toml``), drawn
per vehicle and seed, and the per-vehicle value of each changed quantity at any time of the flight.

A condition is one or more changes, each a ``[[change]]`` table::

    [[change]]
    quantity = "mass"        # one of QUANTITIES
    at_s = [15.0, 30.0]      # when it starts: a range (drawn uniformly per vehicle) or one time
    factor = [1.2, 1.3]      # the vehicle's value is multiplied by this once the change is complete
    ramp_s = 0.0             # 0: a step at at_s; > 0: linear from at_s over ramp_s

The controller is never told: the plant (the flown vehicle's P, :data:`QUANTITIES`) or the motor law
(``motor_tau_s``, eq M1) or one motor's thrust (``motor_thrust``: the plant disturbance's loss of
that motor, ``motor = 1..4`` or 0 for one drawn per vehicle) changes under it
(quadgen/sim/engine/flight.py applies it at agent steps, 0.05 s).  Randomised ranges are for
training; an evaluation cell pins each to one value (:func:`pinned`).  ``wind`` changes the mean
wind of the scenario: its speed from ``initial`` (0: calm until the change) to ``factor`` times the
scenario's, its direction turned by ``turn_deg`` (the disturbance process's mean wind; the turbulence
and the gusts stay as drawn).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from quadgen.data import artefacts
from quadgen.model import layout

__all__ = ["CONDITIONS_DIR", "FACTOR_RANGE", "QUANTITIES", "Change", "ChangeDraw", "Condition", "ConditionError",
           "condition_from_dict", "condition_names", "draw", "get_condition", "load_condition", "pinned",
           "plant_powers"]

#: What a change acts on: per quantity, the flown vehicle's P entries (layout.PARAMS) it scales and
#: the power of the factor each is scaled by; no entries: the motor time constant (eq M1).
#: ``thrust`` (battery sag: less thrust and torque for the same command, the factor eta) is the plant
#: with m / eta and I / eta: a = eta T / m + g and dw/dt = I^-1 eta M (eqs 1-2) exactly, the largest
#: thrust eta Tmax included, since the motor thrusts stay the commanded ones within [0, Tmax].
QUANTITIES: Final[dict[str, tuple[tuple[str, int], ...]]] = {
    "mass": (("m", 1),),                                           # a payload picked up (> 1) or dropped
    "thrust": (("m", -1), ("Ixx", -1), ("Iyy", -1), ("Izz", -1)),  # battery sag (< 1)
    "motor_tau": (),                                               # a hot ESC (> 1)
    "motor_thrust": (),                                            # one motor weaker (< 1): its loss_i
    "wind": (),                                                    # the mean wind: its speed x factor, turned
}

#: Factors outside this are not a flight condition but a broken vehicle (and would fly nothing).
FACTOR_RANGE: Final[tuple[float, float]] = (0.3, 5.0)
#: The shipped condition files.
CONDITIONS_DIR: Final[Path] = artefacts.shipped_path(artefacts.CONDITIONS)


class ConditionError(ValueError):
    """A condition file or table is invalid."""


def _range(value: Any, what: str) -> tuple[float, float]:
    vals = list(value) if isinstance(value, (list, tuple)) else [value]
    if not 1 <= len(vals) <= 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        raise ConditionError(f"{what} must be a number or [low, high], got {value!r}")
    lo, hi = float(vals[0]), float(vals[-1])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ConditionError(f"{what} must be finite with low <= high, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class Change:
    """One change: ``quantity`` (a key of :data:`QUANTITIES`) multiplied by ``factor`` from ``at_s`` on,
    over ``ramp_s`` seconds (each a (low, high) range, equal ends for a fixed value)."""

    quantity: str
    at_s: tuple[float, float]
    factor: tuple[float, float]
    ramp_s: float = 0.0
    #: For ``motor_thrust``: which motor (1-4, PX4 Quad-X order), 0 for one drawn per vehicle.
    motor: int = 0
    #: For ``wind``: the multiplier before the change (0: calm until it starts), and the turn of the mean
    #: wind's direction (deg, clockwise seen from above, a range drawn per vehicle) at its end.
    initial: float = 1.0
    turn_deg: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.quantity not in QUANTITIES:
            raise ConditionError(f"change of {self.quantity!r}: the quantities are {', '.join(QUANTITIES)}")
        if self.quantity == "motor_thrust" and not (self.factor[1] <= 1.0 and 0 <= self.motor <= layout.N_MOTORS):
            raise ConditionError(f"change of motor_thrust: a factor <= 1 (the thrust the motor still gives) and "
                                 f"motor 1-{layout.N_MOTORS} or 0 (drawn), got factor {self.factor}, motor "
                                 f"{self.motor}")
        if self.quantity != "motor_thrust" and self.motor:
            raise ConditionError(f"change of {self.quantity}: motor is for motor_thrust only")
        if self.quantity == "wind":
            if not (math.isfinite(self.initial) and 0.0 <= self.initial <= FACTOR_RANGE[1]):
                raise ConditionError(f"change of wind: initial {self.initial!r} outside [0, {FACTOR_RANGE[1]}]")
            if not all(math.isfinite(v) and -180.0 <= v <= 180.0 for v in self.turn_deg):
                raise ConditionError(f"change of wind: turn_deg {self.turn_deg} outside [-180, 180]")
        elif self.initial != 1.0 or self.turn_deg != (0.0, 0.0):
            raise ConditionError(f"change of {self.quantity}: initial and turn_deg are for wind only")
        if self.at_s[0] < 0:
            raise ConditionError(f"change of {self.quantity}: at_s must be >= 0, got {self.at_s}")
        lo, hi = FACTOR_RANGE
        if not (lo <= self.factor[0] and self.factor[1] <= hi):
            raise ConditionError(f"change of {self.quantity}: factor {self.factor} outside [{lo}, {hi}]")
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= 0):
            raise ConditionError(f"change of {self.quantity}: ramp_s must be >= 0, got {self.ramp_s!r}")


@dataclass(frozen=True)
class Condition:
    """A named set of changes (applied together; two changes of one quantity multiply)."""

    name: str
    changes: tuple[Change, ...]
    description: str = ""


@dataclass(frozen=True)
class ChangeDraw:
    """One episode's changes for N vehicles: per change, each vehicle's start time and factor."""

    condition: Condition
    at_s: np.ndarray      # (changes, N)
    factor: np.ndarray    # (changes, N)
    motor: np.ndarray     # (changes, N) the motor (0-3) of a motor_thrust change; -1 for the others
    turn: np.ndarray      # (changes, N) the turn (rad) of a wind change; 0 for the others

    def _done(self, i: int, t: float) -> np.ndarray:
        change = self.condition.changes[i]
        if change.ramp_s > 0:
            return np.clip((t - self.at_s[i]) / change.ramp_s, 0.0, 1.0)
        return (t >= self.at_s[i]).astype(float)

    def _multiplier(self, i: int, t: float) -> np.ndarray:
        start = self.condition.changes[i].initial
        return start + (self.factor[i] - start) * self._done(i, t)

    def multipliers(self, t: float) -> dict[str, np.ndarray]:
        """Per quantity but ``motor_thrust``, each vehicle's multiplier of its value at time ``t`` (N,);
        1 before a change."""
        n = self.at_s.shape[1]
        own = ("motor_thrust", "wind")        # per motor (motor_thrust), speed and turn (wind): below
        out = {q: np.ones(n) for q in {c.quantity for c in self.condition.changes} if q not in own}
        for i, change in enumerate(self.condition.changes):
            if change.quantity not in own:
                out[change.quantity] = out[change.quantity] * self._multiplier(i, t)
        return out

    @property
    def has_wind(self) -> bool:
        return any(c.quantity == "wind" for c in self.condition.changes)

    def wind(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Each vehicle's multiplier of its mean wind's speed and the turn of its direction (rad) at ``t``."""
        n = self.at_s.shape[1]
        speed, turn = np.ones(n), np.zeros(n)
        for i, change in enumerate(self.condition.changes):
            if change.quantity == "wind":
                speed = speed * self._multiplier(i, t)
                turn = turn + self.turn[i] * self._done(i, t)
        return speed, turn

    @property
    def has_motor_thrust(self) -> bool:
        return any(c.quantity == "motor_thrust" for c in self.condition.changes)

    def motor_thrust(self, t: float) -> np.ndarray:
        """Each vehicle's thrust factor of each motor at time ``t`` (N, 4): 1 for a healthy motor."""
        n = self.at_s.shape[1]
        out = np.ones((n, layout.N_MOTORS))
        for i, change in enumerate(self.condition.changes):
            if change.quantity == "motor_thrust":
                out[np.arange(n), self.motor[i]] *= self._multiplier(i, t)
        return out


#: Spawn key of each vehicle's change draws: its own stream, apart from the disturbance process's (1-4)
#: and the domain randomisation's (7), so a change drawn in training is independent of the rest.
CHANGES_KEY: Final[int] = 8


def draw(condition: Condition, seeds: list[int]) -> ChangeDraw:
    """Each vehicle's change times and factors, a pure function of its seed (its own stream)."""
    n = len(seeds)
    at = np.empty((len(condition.changes), n))
    fac = np.empty_like(at)
    motor = np.full(at.shape, -1, dtype=int)
    turn = np.zeros(at.shape)
    for j, seed in enumerate(seeds):
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(CHANGES_KEY,)))
        for i, c in enumerate(condition.changes):
            at[i, j] = rng.uniform(*c.at_s)
            fac[i, j] = rng.uniform(*c.factor)
            if c.quantity == "motor_thrust":
                motor[i, j] = c.motor - 1 if c.motor else int(rng.integers(layout.N_MOTORS))
            if c.quantity == "wind":
                turn[i, j] = math.radians(rng.uniform(*c.turn_deg))
    return ChangeDraw(condition, at, fac, motor, turn)


def pinned(condition: Condition, at_s: float | None = None, factor: float | None = None) -> Condition:
    """``condition`` with every change fixed: at ``at_s`` (else the middle of its range) and by
    ``factor`` (else the end of its range farthest from 1): a named evaluation cell."""
    def fix(c: Change) -> Change:
        t = at_s if at_s is not None else 0.5 * (c.at_s[0] + c.at_s[1])
        f = factor if factor is not None else max(c.factor, key=lambda v: abs(v - c.initial))
        turn = max(c.turn_deg, key=abs)
        return replace(c, at_s=(t, t), factor=(f, f), turn_deg=(turn, turn))
    return replace(condition, changes=tuple(fix(c) for c in condition.changes))


def condition_from_dict(data: dict[str, Any], name: str) -> Condition:
    """The condition of a parsed condition file (ConditionError naming the key)."""
    extra = [k for k in data if k not in ("change", "description")]
    if extra:
        raise ConditionError(f"condition {name}: unknown key '{extra[0]}' (a condition has [[change]] tables "
                             "and a description)")
    tables = data.get("change")
    if not isinstance(tables, list) or not tables:
        raise ConditionError(f"condition {name}: at least one [[change]] table is needed")
    changes = []
    for k, t in enumerate(tables):
        unknown = [key for key in t if key not in ("quantity", "at_s", "factor", "ramp_s", "motor", "initial",
                                                   "turn_deg")]
        if unknown or "quantity" not in t or "at_s" not in t or "factor" not in t:
            raise ConditionError(f"condition {name}: change {k + 1} needs quantity, at_s and factor (and may set "
                                 f"ramp_s, motor, initial, turn_deg){'; unknown ' + unknown[0] if unknown else ''}")
        initial = t.get("initial", 1.0)
        if not isinstance(initial, (int, float)) or isinstance(initial, bool):
            raise ConditionError(f"condition {name}: change {k + 1}: initial must be a number")
        ramp, motor = t.get("ramp_s", 0.0), t.get("motor", 0)
        if not isinstance(ramp, (int, float)) or isinstance(ramp, bool):
            raise ConditionError(f"condition {name}: change {k + 1}: ramp_s must be a number")
        if not isinstance(motor, int) or isinstance(motor, bool):
            raise ConditionError(f"condition {name}: change {k + 1}: motor must be 1-4, or 0 for one drawn")
        changes.append(Change(str(t["quantity"]), _range(t["at_s"], "at_s"), _range(t["factor"], "factor"),
                              float(ramp), motor, float(initial), _range(t.get("turn_deg", 0.0), "turn_deg")))
    return Condition(name, tuple(changes), str(data.get("description", "")))


def load_condition(path: str | Path) -> Condition:
    """A condition file (ConditionError naming the file for a missing or malformed one)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConditionError(f"cannot read condition file {path}: {exc}") from None
    try:
        return condition_from_dict(data, path.stem)
    except ConditionError as exc:
        raise ConditionError(f"{path}: {exc}") from None


def condition_names() -> tuple[str, ...]:
    """The shipped conditions, by file name."""
    return tuple(sorted(p.stem for p in CONDITIONS_DIR.glob("*.toml")))


def get_condition(name: str) -> Condition:
    """A shipped condition by name, or a condition file by path."""
    if name in condition_names():
        return load_condition(CONDITIONS_DIR / f"{name}.toml")
    if Path(name).suffix == ".toml":
        return load_condition(name)
    raise ConditionError(f"unknown condition {name!r}: one of {', '.join(condition_names())} or a .toml file")


def plant_powers(quantity: str) -> tuple[tuple[int, int], ...]:
    """(layout.PARAMS index, power of the factor) of each P entry a quantity scales; () for the motor's
    (``motor_tau``: eq M1; ``motor_thrust``: the disturbance's loss_i, layout.MOTOR_LOSS) and the wind's."""
    return tuple((layout.PARAMS.index(name), power) for name, power in QUANTITIES[quantity])
