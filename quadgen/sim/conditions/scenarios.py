"""Disturbance scenarios by name (docs/spec.md section 7).

A :class:`~quadgen.sim.conditions.scenario_config.ScenarioConfig` switches each disturbance on or off and holds
its magnitudes (defaults and their sources: :mod:`quadgen.sim.conditions.disturbances`).  Named scenarios
(:func:`get_scenario`) are TOML files shipped in ``quadgen/data/scenarios/``
(:mod:`quadgen.sim.conditions.scenario_files`; a user's file is given by its path wherever a scenario name is
taken):

- ``nominal``: everything off (the paper's training conditions).
- ``drag_gyro``: linear rotor drag and the rotors' gyroscopic torque (omitted in the paper's
  training, reintroduced in its tests).
- ``wind``: mean wind 3 m/s + Dryden turbulence (W20 = 5 m/s) + two 1-cos gusts, with rotor drag
  (the plant feels the wind through it).
- ``sensor_noise``: coloured (Gauss-Markov, 0.5 s) position and velocity estimate errors, white
  attitude and body-rate noise.
- ``gps_bias``: GPS constant bias and random walk on position; with the local origin set at arming
  (``gps_origin_at_arming``, the default, as PX4 does) the bias cancels and the walk remains.
- ``motor_lag``: first-order motor lag, tau = 25 ms.
- ``outdoor``: all of the above (the paper's outdoor flight).
- ``wind3``, ``wind5``: ``wind`` with a mean wind of 3 and 5 m/s; ``motor_lag25``, ``motor_lag50``:
  tau = 25 and 50 ms; ``gps_walk``: the GPS random walk without a bias (the robustness matrix);
- ``sih_estimator``: the errors PX4's EKF2 hands the controller in SIH, measured in the PX4 record's
  runs (bench/sim_ranking.py): per-axis standard deviations, position and velocity coloured.

:class:`quadgen.sim.conditions.disturbance_process.DisturbanceProcess` turns a scenario into the disturbances
the simulator flies.
"""

from __future__ import annotations

from typing import Any

from quadgen.sim.conditions.scenario_config import ScenarioConfig, ScenarioError
from quadgen.sim.conditions.scenario_files import read_scenario_file, shipped_scenarios

__all__ = ["get_scenario", "scenario_names"]


def __getattr__(name: str) -> Any:
    # SCENARIOS is read from the shipped files on first use.
    if name == "SCENARIOS":
        return dict(shipped_scenarios())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def scenario_names() -> tuple[str, ...]:
    """Names accepted by :func:`get_scenario`: the scenario files shipped in quadgen/data/scenarios."""
    return tuple(shipped_scenarios())


def _looks_like_path(text: str) -> bool:
    return text.lower().endswith(".toml") or "/" in text or "\\" in text


def get_scenario(name: str | ScenarioConfig) -> ScenarioConfig:
    """A named scenario, or the scenario file at a path (a :class:`ScenarioConfig` is returned as is).

    A name is one of :func:`scenario_names`; anything ending in ``.toml`` or holding a path separator
    is read as a scenario file (:func:`quadgen.sim.conditions.scenario_files.read_scenario_file`)."""
    if isinstance(name, ScenarioConfig):
        return name
    if not isinstance(name, str):
        raise ScenarioError(f"scenario must be a name or a ScenarioConfig, got {type(name).__name__}")
    shipped = shipped_scenarios()
    key = name.strip().lower()
    if key in shipped:
        return shipped[key]
    if _looks_like_path(name.strip()):
        return read_scenario_file(name.strip())
    raise ScenarioError(f"unknown scenario {name!r}: valid names are {', '.join(shipped)}, or a scenario "
                        "file (a path ending in .toml)")
