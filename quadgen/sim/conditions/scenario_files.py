"""Scenario files: every disturbance magnitude of a :class:`~quadgen.sim.conditions.scenario_config.ScenarioConfig`
in TOML.

A scenario file holds the fields of ``ScenarioConfig`` as top-level keys (any subset: a key not given
keeps the field's default, all disturbances off, or with ``base = "NAME"`` that named scenario's
value, as in sweep files), the gusts as an array of tables ``[[gusts]]``::

    name = "wind5"                          # default: the file's stem
    description = "mean wind 5 m/s towards east, ..."
    drag = true
    mean_wind = true
    mean_wind_ned = [0.0, 5.0, 0.0]         # or mean_wind_speed_mps = 5.0 with mean_wind_towards_deg = 90.0
    turbulence = true
    w20 = 5.0
    gust = true
    motor_tau_s = 0.05                      # the motor time constant, s, instead of the vehicle's
    [[gusts]]
    amplitude_mps = 2.5
    start_s = 17.5
    duration_s = 2.0
    direction_ned = [0.0, 1.0, 0.0]

The named scenarios (``nominal``, ``wind``, ``outdoor``, ...) are such files, shipped in
``quadgen/data/scenarios/`` (their order in ``order.txt``) and read through ``importlib.resources``;
:func:`scenario_toml` writes one.  Every error names the file and the key (an unknown key lists the
valid ones; a wrong type, a negative magnitude, wind without rotor drag are one line each).
"""

from __future__ import annotations

import math
from dataclasses import fields
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from quadgen.data import artefacts
from quadgen.model.params import read_toml
from quadgen.sim.conditions.disturbances import Gust
from quadgen.sim.conditions.scenario_config import ScenarioConfig, ScenarioError

__all__ = ["SCENARIO_KEYS", "read_scenario_file", "scenario_from_table", "scenario_toml", "shipped_scenarios"]

#: Keys of a scenario file: ``base`` (a named scenario the other keys change, as in sweep files), the
#: fields of ScenarioConfig and the mean wind as speed and direction.
WIND_KEYS: tuple[str, str] = ("mean_wind_speed_mps", "mean_wind_towards_deg")
#: The former motor-lag keys, still read (ScenarioConfig's docstring): a switch and a time constant.
LEGACY_MOTOR_KEYS: tuple[str, str] = ("motor_lag", "motor_tau")
SCENARIO_KEYS: tuple[str, ...] = (("base",) + tuple(f.name for f in fields(ScenarioConfig)) + WIND_KEYS
                                  + LEGACY_MOTOR_KEYS)
_GUST_KEYS: tuple[str, ...] = tuple(f.name for f in fields(Gust))
_STRINGS = ("name", "description")
_PACKAGE = "quadgen.data"
_FOLDER = artefacts.SCENARIOS


def _towards(speed: float, deg: float) -> tuple[float, float, float]:
    """NED vector of a horizontal wind of ``speed`` blowing towards ``deg`` (from north towards east);
    exact at multiples of 90 degrees (3 m/s towards 90 is (0, 3, 0), not (1.8e-16, 3, 0))."""
    quarter = deg / 90.0
    if quarter == round(quarter):
        c, s = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(round(quarter)) % 4]
    else:
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return (speed * c + 0.0, speed * s + 0.0, 0.0)


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{where}'{key}' must be a finite number, got {value!r}")
    return float(value)


def _gusts(where: str, value: Any) -> tuple[Gust, ...]:
    if not isinstance(value, list):
        raise ScenarioError(f"{where}'gusts' must be an array of tables [[gusts]], got {value!r}")
    out = []
    for i, g in enumerate(value):
        key = f"gusts[{i}]"
        if not isinstance(g, dict):
            raise ScenarioError(f"{where}'{key}' must be a table with {', '.join(_GUST_KEYS)}, got {g!r}")
        unknown = [k for k in g if k not in _GUST_KEYS]
        if unknown:
            raise ScenarioError(f"{where}unknown key '{key}.{unknown[0]}' (valid keys of a gust: "
                                f"{', '.join(_GUST_KEYS)})")
        missing = [k for k in _GUST_KEYS[:3] if k not in g]
        if missing:
            raise ScenarioError(f"{where}'{key}' has no '{missing[0]}' (a gust needs {', '.join(_GUST_KEYS[:3])})")
        g = dict(g)
        if isinstance(g.get("direction_ned"), list):
            g["direction_ned"] = tuple(g["direction_ned"])
        try:
            out.append(Gust(**g))
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"{where}'{key}': {exc}") from None
    return tuple(out)


def scenario_from_table(data: dict[str, Any], default_name: str = "custom", source: str | None = None
                        ) -> ScenarioConfig:
    """A validated ScenarioConfig from the keys of a scenario file (``source`` prefixes every error)."""
    where = f"{source}: " if source else ""
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}a scenario is a table of keys, got {data!r}")
    unknown = [k for k in data if k not in SCENARIO_KEYS]
    if unknown:
        raise ScenarioError(f"{where}unknown key '{unknown[0]}' (valid keys: {', '.join(SCENARIO_KEYS)})")
    legacy = [k for k in LEGACY_MOTOR_KEYS if k in data]
    if legacy and "motor_tau_s" in data:
        raise ScenarioError(f"{where}'{legacy[0]}' and 'motor_tau_s' both give the motor lag: give 'motor_tau_s' "
                            "only (the motor time constant, s; 0 = no lag)")
    values = {k: v for k, v in data.items() if k not in WIND_KEYS and k != "base"}
    base = None
    if "base" in data:
        if not isinstance(data["base"], str) or data["base"].strip().lower() not in shipped_scenarios():
            raise ScenarioError(f"{where}'base' must name a shipped scenario ({', '.join(shipped_scenarios())}), "
                                f"got {data['base']!r}")
        base = shipped_scenarios()[data["base"].strip().lower()]
    for key in _STRINGS:
        if key in values and not isinstance(values[key], str):
            raise ScenarioError(f"{where}'{key}' must be a string, got {values[key]!r}")
    given = [k for k in WIND_KEYS if k in data]
    if given:
        if "mean_wind_ned" in data:
            raise ScenarioError(f"{where}'{given[0]}' and 'mean_wind_ned' both give the mean wind: give one of them")
        if len(given) != 2:
            raise ScenarioError(f"{where}'{given[0]}' needs '{(set(WIND_KEYS) - set(given)).pop()}' too "
                                "(the mean wind is a speed and the direction it blows towards)")
        speed = _number(where, WIND_KEYS[0], data[WIND_KEYS[0]])
        if speed < 0:
            raise ScenarioError(f"{where}'{WIND_KEYS[0]}' must not be negative, got {speed!r}")
        values["mean_wind_ned"] = _towards(speed, _number(where, WIND_KEYS[1], data[WIND_KEYS[1]]))
    if "gusts" in values:
        values["gusts"] = _gusts(where, values["gusts"])
    values.setdefault("name", default_name)
    if base is not None:
        changed = sorted(set(data) - {"base", "name", "description"})
        values.setdefault("description", f"{base.name} with {', '.join(changed) or 'nothing'} changed")
    try:
        return base.replace(**values) if base is not None else ScenarioConfig(**values)
    except ScenarioError as exc:
        raise ScenarioError(f"{where}{exc}") from None


def read_scenario_file(path: str | Path) -> ScenarioConfig:
    """The scenario of a TOML file (its ``name`` defaults to the file's stem); ScenarioError naming the
    file and the key for anything wrong."""
    path = Path(path)
    data = read_toml(path, "scenario file", ScenarioError)
    return scenario_from_table(data, default_name=path.stem, source=str(path))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value))


#: Comment lines of :func:`scenario_toml`, before the first key of each group.
_GROUPS: tuple[tuple[str, str], ...] = (
    ("drag", "Linear rotor drag (acceleration per airspeed, 1/s) and the rotors' gyroscopic torque "
             "(rotor inertia, kg m^2)"),
    ("mean_wind", "Wind, felt only through the rotor drag: mean (NED, m/s), Dryden turbulence (w20: wind "
                  "speed at 20 ft, m/s), 1-cos gusts ([[gusts]] below)"),
    ("sensor_noise", "Measurement noise (standard deviations, per axis): position m, velocity m/s, attitude "
                     "rad, body rates rad/s; position and velocity errors coloured with estimate_corr_s"),
    ("gps", "GPS: constant bias (std, m) and random walk (m/sqrt(s)) on position; origin at arming: the "
            "bias cancels"),
    ("motor_tau_s", "First-order motor lag: the time constant (s; 0 = none) instead of the vehicle's "
                    "([vehicle] motor_tau_s; no key: the vehicle's), and a constant external force (NED, N)"),
    ("randomize", "Per-vehicle randomisation of every magnitude (factor in 1 +- randomize), wind heading, "
                  "Dryden floors"),
)


def scenario_toml(cfg: ScenarioConfig) -> str:
    """The scenario file of ``cfg``: every field, floats exact (``read_scenario_file`` reads back ``cfg``)."""
    comments = dict(_GROUPS)
    lines = [f"# quadgen scenario {cfg.name!r}: every disturbance switch and magnitude (docs/robustness.md).",
             f"name = {_toml_value(cfg.name)}", f"description = {_toml_value(cfg.description)}"]
    for f in fields(cfg):
        if f.name in ("name", "description", "gusts"):
            continue
        if f.name in comments:
            lines += ["", f"# {comments[f.name]}"]
        value = getattr(cfg, f.name)
        if value is None:                       # TOML has no null: the key left out (the default)
            lines.append(f"# {f.name}: not set")
            continue
        lines.append(f"{f.name} = {_toml_value(value)}")
    for g in cfg.gusts:
        lines += ["", "[[gusts]]  # peak amplitude (m/s), start and duration (s), direction (NED)"]
        lines += [f"{k} = {_toml_value(getattr(g, k))}" for k in _GUST_KEYS]
    return "\n".join(lines) + "\n"


@lru_cache(maxsize=1)
def shipped_scenarios() -> dict[str, ScenarioConfig]:
    """The named scenarios: the files shipped in quadgen/data/scenarios, in the order of its order.txt
    (files not listed there follow in alphabetical order)."""
    folder = resources.files(_PACKAGE).joinpath(_FOLDER)
    files = {p.name[:-5]: p for p in folder.iterdir() if p.name.endswith(".toml")}
    listed = [n.strip() for n in folder.joinpath("order.txt").read_text().splitlines() if n.strip()]
    names = [n for n in listed if n in files] + sorted(set(files) - set(listed))
    out: dict[str, ScenarioConfig] = {}
    for name in names:
        cfg = read_scenario_file(Path(str(files[name])))
        if cfg.name != name:
            raise ScenarioError(f"shipped scenario file {name}.toml names itself {cfg.name!r}")
        out[name] = cfg
    return out
