"""Plant-parameter files: a simulated vehicle that differs from the controller's model.

``--params`` sets the parameters of both the generated controller and the simulated plant, so a
"mass +20 %" there is known to the feedback linearisation and changes nothing about the mismatch.
``--plant-params FILE`` sets the plant alone::

    [vehicle]            # any field of the parameter file's [vehicle] table (mass, inertia, arm, Tmax,
    m = 1.44             # motor_tau_s, ...)
    Ixx = 0.01703
    [plant]              # optional: what the simulated vehicle has that the controller's model has not
    drag_xy = 0.2        # linear rotor drag, 1/s (turns the scenario's rotor drag on with these values)
    drag_z = 0.07
    motor_tau_s = 0.04   # first-order motor time constant, s (0 = none), over the scenario's too

The ``[vehicle]`` keys override the controller's model (``--params``, else the shipped defaults), so
the file states only what differs; the result is validated exactly like a parameter file (every key
known, positive mass and inertia, the triangle inequality, 4 Tmax > m g, ...).  The motor time
constant flown: ``[plant] motor_tau_s`` where given, else the scenario's ``motor_tau_s`` where it sets
one, else the plant's ``[vehicle] motor_tau_s`` (the model's unless this file changes it).  Other tables of the
parameter file (gains, controller, agent, ...) belong to the controller and are refused.  The flight
then runs the controller on the model's P and the plant on this one (``quadgen.sim.engine.flight``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from quadgen.model.params import Params, ParamsError, params_from_dict, read_toml
from quadgen.sim.conditions.params_record import params_dict

__all__ = ["PLANT_KEYS", "PlantSpec", "load_plant_params", "plant_from_dict", "plant_toml",
           "scaled_plant"]

#: Keys of the optional [plant] table.
PLANT_KEYS: tuple[str, ...] = ("drag_xy", "drag_z", "motor_tau_s")


@dataclass(frozen=True)
class PlantSpec:
    """The simulated vehicle: its parameters and, where set, its rotor drag and motor lag."""

    params: Params
    drag_xy: float | None = None
    drag_z: float | None = None
    motor_tau_s: float | None = None
    source: str = "<plant>"

    def scenario(self, scenario: Any) -> Any:
        """``scenario`` (a ScenarioConfig) with this plant's drag and motor lag put in (unchanged if unset)."""
        changes: dict[str, Any] = {}
        if self.drag_xy is not None or self.drag_z is not None:
            changes["drag"] = True
            if self.drag_xy is not None:
                changes["drag_xy"] = self.drag_xy
            if self.drag_z is not None:
                changes["drag_z"] = self.drag_z
        if self.motor_tau_s is not None:
            changes["motor_tau_s"] = self.motor_tau_s
        return scenario.replace(**changes) if changes else scenario

    def differs_from(self, model: Params) -> bool:
        """True when this plant is not the controller's model (P differs, or drag or lag are set)."""
        return (self.params.to_vector().tolist() != model.to_vector().tolist()
                or any(v is not None for v in (self.drag_xy, self.drag_z, self.motor_tau_s)))


def _model_dict(model: Params) -> dict[str, Any]:
    return params_dict(model)


def plant_from_dict(data: dict[str, Any], model: Params, source: str = "<dict>") -> PlantSpec:
    """The plant of a plant-parameter table over the controller's ``model`` (ParamsError naming the key)."""
    extra = [k for k in data if k not in ("vehicle", "plant")]
    if extra:
        raise ParamsError(f"'{extra[0]}' in a plant-parameter file: only [vehicle] (and [plant]: "
                          f"{', '.join(PLANT_KEYS)}) describe the simulated vehicle; the controller's "
                          "model is --params")
    vehicle = data.get("vehicle", {})
    if not isinstance(vehicle, dict):
        raise ParamsError(f"'vehicle' must be a table, got {vehicle!r}")
    base = _model_dict(model)
    unknown = [k for k in vehicle if k not in base["vehicle"]]
    if unknown:
        raise ParamsError(f"unknown key 'vehicle.{unknown[0]}' (valid keys here: {', '.join(sorted(base['vehicle']))})")
    merged = {**base, "vehicle": {**base["vehicle"], **{k: v for k, v in vehicle.items() if k != "mass_distribution"}}}
    if "mass_distribution" in vehicle:
        if not isinstance(vehicle["mass_distribution"], dict):
            raise ParamsError(f"'vehicle.mass_distribution' must be a table, got {vehicle['mass_distribution']!r}")
        merged["vehicle"]["mass_distribution"] = {**base["vehicle"]["mass_distribution"],
                                                  **vehicle["mass_distribution"]}
    params = params_from_dict(merged, source=source)
    plant = data.get("plant", {})
    if not isinstance(plant, dict):
        raise ParamsError(f"'plant' must be a table, got {plant!r}")
    values: dict[str, float] = {}
    for key, value in plant.items():
        if key not in PLANT_KEYS:
            raise ParamsError(f"unknown key 'plant.{key}' (valid keys here: {', '.join(PLANT_KEYS)})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParamsError(f"'plant.{key}' must be a finite number, got {value!r}")
        if value < 0:
            raise ParamsError(f"'plant.{key}' must not be negative, got {value!r}")
        values[key] = float(value)
    return PlantSpec(params=params, source=source, **values)


def load_plant_params(path: str | Path, model: Params) -> PlantSpec:
    """The plant of a plant-parameter file (see the module docstring); ParamsError naming file and key."""
    path = Path(path)
    data = read_toml(path, "plant-parameter file")
    try:
        return plant_from_dict(data, model, source=str(path))
    except ParamsError as exc:
        raise ParamsError(f"{path}: {exc}") from None


def scaled_plant(model: Params, mass: float = 1.0, inertia: float = 1.0) -> PlantSpec:
    """The model's vehicle with its mass and its three inertias multiplied by ``mass`` and ``inertia``."""
    v = model.vehicle
    return plant_from_dict({"vehicle": {"m": v.m * mass, "Ixx": v.Ixx * inertia, "Iyy": v.Iyy * inertia,
                                        "Izz": v.Izz * inertia}}, model,
                           source=f"<mass x{mass:g}, inertia x{inertia:g}>")


def plant_toml(spec: PlantSpec) -> str:
    """The plant as a plant-parameter file (every [vehicle] field; [plant] where set), for a run's record."""
    data: dict[str, Any] = {"vehicle": params_dict(spec.params)["vehicle"]}
    plant = {k: getattr(spec, k) for k in PLANT_KEYS if getattr(spec, k) is not None}
    if plant:
        data["plant"] = plant
    return f"# The simulated vehicle (plant parameters), from {spec.source}.\n" + tomli_w.dumps(data)
