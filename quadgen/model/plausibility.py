"""The envelope of plausible values: what a flight's inputs may be, and what a flight may reach before
it counts as diverged (docs/plausibility.md, whose table :func:`envelope_markdown` writes).

Validity (a parameter file's positive mass, a scenario's non-negative noise, ...) is checked by the
readers themselves; this module is the second, physical line: values that are valid but absurd for
a quadrotor of this class (a mean wind of 1e6 m/s, a gain of 1e300), which the simulator would fly
to a figure that looks like any other.

- **Inputs** (:data:`INPUT_BOUNDS`): wind, gusts and turbulence, an external force, the motor lag,
  the vehicle's mass and inertia against the nominal vehicle (quadgen/data/default_params.toml), the
  simulated vehicle's against the controller's model, the controller and agent rates, and the gains
  against the box the optimiser and the agent search (eq 22: k0 (1 +- a) around the controller's
  manual gains) or, for the gains neither tunes, a ratio to the controller's.  The ``*_violations``
  functions return one line per value outside (an empty list: inside); :func:`refuse` turns them
  into the caller's error (one line) unless the command was given ``--force``.
- **Flight** (:data:`FLIGHT_BOUNDS`): the tilt, the distance from the reference and the speed a
  flight may reach, and a finite state; :mod:`quadgen.sim.engine.divergence` checks every flight against
  them at every agent step.

Every number is here once; the docs' table is :func:`envelope_markdown` (tests/test_plausibility.py
checks that docs/plausibility.md holds it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Final

import numpy as np

from quadgen.model import layout
from quadgen.model.envelope import VELOCITY_MAX_MPS
from quadgen.model.params import DEPLOYED, Params, load_controller, load_params

__all__ = ["FLIGHT_BOUNDS", "INPUT_BOUNDS", "Bound", "envelope_markdown", "gains_violations", "params_violations",
           "plant_violations", "refuse", "scenario_violations", "value_violations"]

#: Knots to m/s.
_KNOT_MPS: Final[float] = 0.514444


@dataclass(frozen=True)
class Bound:
    """One quantity's plausible range: ``low`` .. ``high`` in ``unit`` (a factor where ``relative_to``
    names what it multiplies), checked in ``checked`` (where the value enters), for the reason ``why``."""

    name: str
    quantity: str
    low: float
    high: float
    unit: str
    relative_to: str
    checked: str
    why: str
    range_text: str = ""

    def contains(self, value: float) -> bool:
        """``low <= value <= high`` (a relative tolerance of 1e-12 on both ends); NaN is outside."""
        tol = 1e-12 * max(abs(self.low), abs(self.high), 1.0)
        return bool(self.low - tol <= value <= self.high + tol)

    def range(self) -> str:
        """The range as the table and the messages write it."""
        if self.range_text:
            return self.range_text
        unit = f" {self.unit}" if self.unit else ""
        if self.relative_to:
            return f"x{self.low:g} .. x{self.high:g}"
        return f"{self.low:g} .. {self.high:g}{unit}"


#: Wind speed of MIL-F-8785C's "severe" turbulence at 20 ft, 45 kt: above it no multicopter of this class
#: flies (quadgen's wind scenarios fly 3 and 5 m/s; the Dryden default W20 is 5 m/s).
WIND_MAX_MPS: Final[float] = round(45 * _KNOT_MPS, 2)
#: Largest plausible motor time constant (s): real motors of this class respond in 10-50 ms, large lifters in
#: about 0.1 s (the PX4 comparison flies up to 120 ms; the cascade controller is stable to 349 ms).
MOTOR_TAU_PLAUSIBLE_S: Final[float] = 0.3
#: The vehicle of a parameter file against the nominal one: its mass within a factor of 10 either way ...
VEHICLE_MASS_RATIO: Final[tuple[float, float]] = (0.1, 10.0)
#: ... and its inertias within the factor of geometrically similar vehicles of those masses (I ~ m^(5/3)).
VEHICLE_INERTIA_RATIO: Final[tuple[float, float]] = (VEHICLE_MASS_RATIO[0] ** (5 / 3), VEHICLE_MASS_RATIO[1] ** (5 / 3))
#: The simulated vehicle (a plant file) against the controller's model: a factor of 2 either way in mass
#: and in each inertia (the robustness matrix flies 0.85-1.3, the PX4 comparison 0.5-2).
MISMATCH_RATIO: Final[tuple[float, float]] = (0.5, 2.0)
#: Controller rates PX4 runs its rate loop at (IMU_GYRO_RATEMAX 250-2000 Hz; quadgen's 400 Hz), with margin.
CONTROLLER_RATE_HZ: Final[tuple[float, float]] = (100.0, 2000.0)
#: The agent's period Ts: the paper's 0.05 s within a factor of 5 below and 10 above.
AGENT_PERIOD_S: Final[tuple[float, float]] = (0.01, 0.5)
#: A gain neither the optimiser nor the agent tunes, against the controller's (or the nominal controller's).
GAIN_RATIO: Final[tuple[float, float]] = (0.1, 10.0)

#: The flight envelope: a flight that leaves it has diverged (quadgen.sim.engine.divergence).
TILT_MAX_DEG: Final[float] = 90.0
DISTANCE_MAX_M: Final[float] = 100.0

_SCEN = "--scenario, robustness --conditions"
_PARAMS = "--params"
_PLANT = "--plant-params"
_GAINS = "gains files"

#: Every input bound, by name.
INPUT_BOUNDS: Final[dict[str, Bound]] = {b.name: b for b in (
    Bound("wind", "mean wind speed ‖mean_wind_ned‖", 0.0, WIND_MAX_MPS, "m/s", "", _SCEN,
          "MIL-F-8785C severe turbulence, W20 = 45 kt; quadgen's wind scenarios fly 3 and 5 m/s"),
    Bound("gust", "gust peak amplitude_mps", 0.0, WIND_MAX_MPS, "m/s", "", _SCEN, "the same wind bound"),
    Bound("w20", "Dryden wind at 20 ft w20", 0.0, WIND_MAX_MPS, "m/s", "", _SCEN,
          "MIL-F-8785C: light 15 kt, moderate 30 kt, severe 45 kt"),
    Bound("external_force", "external force ‖external_force_ned‖", 0.0, 1.0, "", "the vehicle's weight m g", _SCEN,
          "a push beyond the weight is a collision, not a disturbance"),
    Bound("motor_tau", "motor time constant motor_tau_s", 0.0, MOTOR_TAU_PLAUSIBLE_S, "s", "",
          f"{_SCEN}, {_PARAMS}, {_PLANT}, linearize --motor-tau",
          "motors of this class: 10-50 ms; the PX4 comparison flies up to 120 ms"),
    Bound("vehicle_mass", "vehicle mass m", *VEHICLE_MASS_RATIO, "", "the nominal vehicle (default_params.toml)",
          _PARAMS, "a vehicle 10x lighter or heavier is not of this class"),
    Bound("vehicle_inertia", "vehicle inertia Ixx, Iyy, Izz", *VEHICLE_INERTIA_RATIO, "",
          "the nominal vehicle (default_params.toml)", _PARAMS,
          "the mass range, scaled as geometrically similar vehicles (I ~ m^(5/3))",
          range_text=f"x{VEHICLE_INERTIA_RATIO[0]:.3g} .. x{VEHICLE_INERTIA_RATIO[1]:.3g}"),
    Bound("plant_mass", "simulated mass m", *MISMATCH_RATIO, "", "the controller's model (--params)", _PLANT,
          "a model off by more than 2x is another vehicle; the robustness matrix flies 0.85-1.3"),
    Bound("plant_inertia", "simulated inertia Ixx, Iyy, Izz", *MISMATCH_RATIO, "", "the controller's model (--params)",
          _PLANT, "the PX4 comparison flies inertia x0.5 and x2"),
    Bound("controller_rate", "controller rate controller.rate_hz", *CONTROLLER_RATE_HZ, "Hz", "", _PARAMS,
          "PX4's rate loop runs at 250-2000 Hz (IMU_GYRO_RATEMAX); quadgen's 400 Hz"),
    Bound("agent_period", "agent period agent.period_s", *AGENT_PERIOD_S, "s", "", _PARAMS,
          "the paper's Ts = 0.05 s within a factor of 5 below and 10 above"),
    Bound("tuned_gain", "tuned gain (kP1_att, kP1_psi, kP2_att, kP2_psi, kD_att)", float("nan"), float("nan"), "",
          "the controller's manual gain k0 (a: its agent.gain_law_a)", _GAINS,
          "the box the optimiser and the agent search (eq 22)", range_text="k0 (1 - a) .. k0 (1 + a)"),
    Bound("gain", "other gain (the outer loops kP1_z, kP2_z, kP1_xy, kP2_xy, kD_xy)", *GAIN_RATIO, "",
          "the controller's manual gain (gains files) or the nominal controller's (parameter files)",
          f"{_GAINS}, {_PARAMS}", "both named controllers lie within it (cascade's kP1_z is 0.13 of the paper's)"),
    Bound("integral_gain", "integral gain kI_z, kI_xy", 0.0, GAIN_RATIO[1], "",
          "the controller's, or the deployed controller's where it is 0", f"{_GAINS}, {_PARAMS}",
          "zero (no integral action) up to 10x the cascade controller's"),
)}

#: Every flight bound, by name: a flight beyond one has diverged (checked at every agent step).
FLIGHT_BOUNDS: Final[dict[str, Bound]] = {b.name: b for b in (
    Bound("tilt", "tilt of the thrust axis from the vertical", 0.0, TILT_MAX_DEG, "deg", "",
          "every flight",
          "at 90 deg the rotors no longer hold the vehicle up; the controller commands at most its tilt_max_deg"),
    Bound("distance", "distance from the reference position", 0.0, DISTANCE_MAX_M, "m", "",
          "every flight", "in-control flights stay within 4 m (measured: wind5, waypoints, mass +20 %)"),
    Bound("speed", "speed ‖v‖", 0.0, VELOCITY_MAX_MPS, "m/s", "", "every flight",
          "the controller's own input envelope (quadgen/model/envelope.py)"),
    Bound("finite", "state and attitude error", float("nan"), float("nan"), "", "", "every flight",
          "a NaN or infinite state is no flight", range_text="finite"),
)}


def _outside(bound: Bound, value: float, what: str = "", against: str = "") -> str | None:
    if bound.contains(value):
        return None
    label = what or bound.quantity
    unit = f" {bound.unit}" if bound.unit and not bound.relative_to else ""
    relative = against or bound.relative_to
    where = f" of {relative}" if relative else ""
    return f"{label} {value:.4g}{unit} is outside the plausible {bound.range()}{where}"


def value_violations(name: str, value: float, what: str = "", against: str = "") -> list[str]:
    """One line when ``value`` lies outside input bound ``name`` (``what`` names the value, ``against`` what a
    relative bound's factor multiplies, default the bound's own), else []."""
    line = _outside(INPUT_BOUNDS[name], float(value), what, against)
    return [] if line is None else [line]


def scenario_violations(scenario: Any, params: Params) -> list[str]:
    """The disturbances of a scenario (a :class:`quadgen.sim.conditions.scenario_config.ScenarioConfig`) that are on
    and beyond the envelope, each at its largest per-vehicle draw (``randomize`` scales it by up to 1 + r)."""
    r = 1.0 + float(scenario.randomize)
    out: list[str] = []
    if scenario.mean_wind:
        out += value_violations("wind", r * float(np.linalg.norm(scenario.mean_wind_ned)), "mean wind")
    if scenario.gust:
        for i, g in enumerate(scenario.gusts):
            out += value_violations("gust", r * g.amplitude_mps, f"gusts[{i}].amplitude_mps")
    if scenario.turbulence:
        out += value_violations("w20", r * scenario.w20, "w20")
    if scenario.external_force:
        weight = params.vehicle.m * params.vehicle.g
        out += value_violations("external_force", r * float(np.linalg.norm(scenario.external_force_ned)) / weight,
                                "external force")
    if scenario.motor_tau_s is not None:
        out += value_violations("motor_tau", r * scenario.motor_tau_s, "motor_tau_s")
    return out


def _ratio_lines(name: str, values: Sequence[float], reference: Sequence[float], labels: Sequence[str]) -> list[str]:
    out: list[str] = []
    for v, ref, label in zip(values, reference, labels, strict=True):
        out += value_violations(name, v / ref, f"{label} ratio")
    return out


@lru_cache(maxsize=1)
def _nominal() -> Params:
    return load_params()


@lru_cache(maxsize=1)
def _deployed_gains() -> np.ndarray:
    return load_controller(DEPLOYED).gains.to_vector()


def _gain_lines(gains: np.ndarray, reference: np.ndarray, against: str, skip: Sequence[int] = ()) -> list[str]:
    """Each gain (layout.GAINS) not in ``skip`` against ``reference`` (``against`` names it): the ratio
    window, or for an integral gain 0 .. 10x the reference (the deployed controller's where that is 0)."""
    out: list[str] = []
    for i, name in enumerate(layout.GAINS):
        if i in skip:
            continue
        if name in layout.INTEGRAL_GAINS:
            zero = not reference[i] > 0
            ref = _deployed_gains()[i] if zero else reference[i]
            out += value_violations("integral_gain", gains[i] / ref, f"{name} = {gains[i]:g}, ratio",
                                    f"the {DEPLOYED} controller's {ref:g}" if zero else f"{against} {ref:g}")
        else:
            out += value_violations("gain", gains[i] / reference[i], f"{name} = {gains[i]:g}, ratio",
                                    f"{against} {reference[i]:g}")
    return out


def params_violations(params: Params) -> list[str]:
    """A parameter file's vehicle, rates, motor lag and gains beyond the envelope (against the nominal)."""
    v, n = params.vehicle, _nominal().vehicle
    out = value_violations("vehicle_mass", v.m / n.m, "mass ratio")
    out += _ratio_lines("vehicle_inertia", (v.Ixx, v.Iyy, v.Izz), (n.Ixx, n.Iyy, n.Izz), ("Ixx", "Iyy", "Izz"))
    out += value_violations("motor_tau", v.motor_tau_s, "vehicle.motor_tau_s")
    out += value_violations("controller_rate", params.controller.rate_hz, "controller.rate_hz")
    out += value_violations("agent_period", params.agent.period_s, "agent.period_s")
    return out + _gain_lines(params.gains.to_vector(), _nominal().gains.to_vector(),
                             "the paper's manual gain (default_params.toml)")


def plant_violations(plant: Params, model: Params, motor_tau_s: float | None = None) -> list[str]:
    """The simulated vehicle against the controller's model (and the plant file's [plant] motor_tau_s)."""
    p, m = plant.vehicle, model.vehicle
    out = value_violations("plant_mass", p.m / m.m, "simulated mass ratio")
    out += _ratio_lines("plant_inertia", (p.Ixx, p.Iyy, p.Izz), (m.Ixx, m.Iyy, m.Izz),
                        ("simulated Ixx", "simulated Iyy", "simulated Izz"))
    out += value_violations("motor_tau", p.motor_tau_s, "vehicle.motor_tau_s")
    if motor_tau_s is not None:
        out += value_violations("motor_tau", motor_tau_s, "plant.motor_tau_s")
    return out


def gains_violations(gains: Any, params: Params) -> list[str]:
    """A gain vector (layout.GAINS) against the controller of ``params``: the five tuned gains inside the
    gain law's box k0 (1 +- a) of eq (22), the others within the ratio window of the controller's."""
    k = np.asarray(gains, dtype=float).reshape(layout.N_GAINS)
    k0 = params.gains.to_vector()
    a = params.agent.gain_law_a
    out: list[str] = []
    for i in layout.TUNED_INDEX:
        lo, hi = k0[i] * (1 - a), k0[i] * (1 + a)
        if not (lo * (1 - 1e-12) <= k[i] <= hi * (1 + 1e-12)):
            out.append(f"tuned gain '{layout.GAINS[i]}' = {k[i]:g} lies outside the gain law's box [{lo:g}, {hi:g}] "
                       f"= {k0[i]:g} (1 +- {a:g}) around the controller's manual gain (eq 22)")
    return out + _gain_lines(k, k0, "the controller's manual gain", skip=layout.TUNED_INDEX)


def refuse(lines: Sequence[str], source: str, error: Callable[[str], Exception], force: bool,
           note: Callable[[str], None] | None = None) -> None:
    """Raise ``error`` with the first of ``lines`` (one line, naming ``source`` and how many more there are)
    unless ``force``; with ``force``, hand each line to ``note`` (a flight beyond the envelope, said so)."""
    if not lines:
        return
    if force:
        for line in lines:
            if note is not None:
                note(f"note: {source}: {line} (flown anyway: --force)")
        return
    more = f" (and {len(lines) - 1} more)" if len(lines) > 1 else ""
    raise error(f"{source}: {lines[0]}{more} (docs/plausibility.md; --force flies it anyway)")


def envelope_markdown() -> str:
    """The envelope as the Markdown tables of docs/plausibility.md (inputs, then the flight)."""
    def rows(bounds: dict[str, Bound], head: str) -> list[str]:
        out = [f"| {head} | plausible | relative to | checked in | why |", "|---|---|---|---|---|"]
        for b in bounds.values():
            out.append(f"| {b.quantity} | {b.range()} | {b.relative_to or '-'} | {b.checked} | {b.why} |")
        return out

    return "\n".join(rows(INPUT_BOUNDS, "input") + [""] + rows(FLIGHT_BOUNDS, "flight")) + "\n"
