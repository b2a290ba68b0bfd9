"""Conditions that change during a flight, in SIH: parameters of the simulated vehicle set mid-mission
(docs/px4_sih.md, "Changes during a flight").

SIH reloads its parameters whenever one changes (``Sih::parameters_updated``: mass, inertia, thrust,
motor lag, drag), so a payload picked up is ``SIH_MASS`` raised at a time, battery sag ``SIH_T_MAX``
lowered over a ramp, a hot ESC ``SIH_T_TAU`` raised.  The controllers are not told.  The mission sends
each change as a MAVLink PARAM_SET (no pxh client, so the Offboard stream never pauses) at its time,
counted from the start of the mission's first phase after the take-off (the Offboard window, or Hold);
a ramp is sent as steps every ``RAMP_STEP_S`` seconds, linear from the value before to the target.

Text form (``--change``): ``AT[+RAMP]:NAME=VALUE[,NAME=VALUE...]``, seconds, e.g. ``10:SIH_MASS=1.56``
(a step at 10 s) or ``5+20:SIH_T_MAX=7.2`` (from 5 s to 25 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Interval between the steps of a ramp (s of PX4 time).
RAMP_STEP_S = 0.5
#: The SIH parameters a change may set (SIH reloads them in flight).
CHANGEABLE = ("SIH_MASS", "SIH_IXX", "SIH_IYY", "SIH_IZZ", "SIH_T_MAX", "SIH_Q_MAX", "SIH_T_TAU",
              "SIH_KDV", "SIH_KDW")


class ChangeError(ValueError):
    """A change that cannot be flown (one line for the user)."""


@dataclass(frozen=True)
class ParamChange:
    """SIH parameters ``values`` reached at ``at_s + ramp_s`` s (a step when ``ramp_s`` is 0)."""

    at_s: float
    values: tuple[tuple[str, float], ...]
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.at_s) and self.at_s >= 0):
            raise ChangeError(f"change at {self.at_s!r} s: a time >= 0")
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= 0):
            raise ChangeError(f"change ramp {self.ramp_s!r} s: a duration >= 0")
        if not self.values:
            raise ChangeError("a change sets at least one SIH parameter")
        for name, value in self.values:
            if name not in CHANGEABLE:
                raise ChangeError(f"change of {name}: one of {', '.join(CHANGEABLE)} (SIH reloads these in flight)")
            drag = name in ("SIH_KDV", "SIH_KDW")
            if not math.isfinite(value) or (value < 0 if drag else value <= 0):
                raise ChangeError(f"change {name}={value!r}: must be finite and {'>= 0' if drag else 'positive'}")
            if name == "SIH_T_TAU" and value < 0.002:
                raise ChangeError(f"change SIH_T_TAU={value!r}: SIH's motor model needs >= 0.002 s")

    @property
    def label(self) -> str:
        what = ",".join(f"{k}={v:g}" for k, v in self.values)
        return f"{self.at_s:g}{f'+{self.ramp_s:g}' if self.ramp_s else ''}:{what}"

    def schedule(self, before: dict[str, float]) -> list[tuple[float, str, float]]:
        """(time, name, value) to send: the target at ``at_s``, or the ramp from the values ``before``."""
        if self.ramp_s <= 0:
            return [(self.at_s, k, v) for k, v in self.values]
        n = max(1, math.ceil(self.ramp_s / RAMP_STEP_S))
        out = []
        for i in range(1, n + 1):
            f = i / n
            out += [(self.at_s + f * self.ramp_s, k, before[k] + f * (v - before[k])) for k, v in self.values]
        return out


def parse_change(text: str) -> ParamChange:
    """``AT[+RAMP]:NAME=VALUE[,NAME=VALUE...]`` as a ParamChange (ChangeError for anything else)."""
    when, sep, what = text.partition(":")
    at, plus, ramp = when.partition("+")
    try:
        at_s, ramp_s = float(at), float(ramp) if plus else 0.0
    except ValueError:
        raise ChangeError(f"--change {text!r}: give AT[+RAMP]:NAME=VALUE[,...] (seconds)") from None
    values = []
    for item in what.split(",") if sep else []:
        name, eq, value = item.partition("=")
        try:
            values.append((name.strip().upper(), float(value)))
        except ValueError:
            raise ChangeError(f"--change {text!r}: {item!r} is not NAME=VALUE") from None
        if not eq:
            raise ChangeError(f"--change {text!r}: {item!r} is not NAME=VALUE")
    if not sep or not values:
        raise ChangeError(f"--change {text!r}: give AT[+RAMP]:NAME=VALUE[,...] (seconds)")
    return ParamChange(at_s, tuple(values), ramp_s)


def merged_schedule(changes: tuple[ParamChange, ...], vehicle: dict[str, float]) -> list[tuple[float, str, float]]:
    """Every PARAM_SET of ``changes`` in time order; each ramp starts from the value the earlier
    changes left (``vehicle``: the SIH parameters at take-off)."""
    now = dict(vehicle)
    out: list[tuple[float, str, float]] = []
    for c in sorted(changes, key=lambda c: c.at_s):
        out += c.schedule(now)
        now.update(dict(c.values))
    return sorted(out, key=lambda s: s[0])
