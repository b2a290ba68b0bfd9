"""``quadgen vehicle fit``: a vehicle file from one flight log and the vehicle's mass (docs/vehicle.md).

A log determines what changes the motion it records (quadgen.logs.identify): the hover ratio
m g / (4 Tmax), the inertias relative to the torque map, the motor time constant and the drag.
Given the mass (weighed) and, where known, the arm length and the yaw torque ratio, these are the
vehicle's Tmax, Ixx, Iyy, Izz, ``motor_tau_s``, ``drag_xy`` and ``drag_z``.  A quantity whose
uncertainty (one standard deviation, cluster-robust) exceeds :data:`MAX_REL_SIGMA` of its value is
not identified by that flight: the fit refuses with one line rather than write a vehicle file a
controller would trust (fly the identification flight, ``quadgen px4 --mission ident``).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from quadgen.logs.errors import LogError
from quadgen.logs.identify_report import identify_log
from quadgen.logs.segments import Window
from quadgen.model.params import Params, ParamsError, params_from_dict
from quadgen.model.vehicle_file import VehicleFile
from quadgen.sim.conditions.params_record import params_dict

#: Largest relative one-sigma uncertainty of an identified quantity (above: not identified).
MAX_REL_SIGMA = 0.25
#: Below this a motor time constant's uncertainty is accepted whatever its ratio (s): a fast motor.
MOTOR_TAU_SIGMA_FLOOR_S = 0.005
#: The vehicle file's identified fields and where the fit reports them.
IDENTIFIED: dict[str, tuple[str, str]] = {
    "Tmax": ("derived", "Tmax"), "Ixx": ("derived", "Ixx"), "Iyy": ("derived", "Iyy"), "Izz": ("derived", "Izz"),
    "motor_tau_s": ("fit", "motor_tau_s"), "drag_xy": ("fit", "drag_xy"), "drag_z": ("fit", "drag_z"),
}


class VehicleFitError(ValueError):
    """The log, the mass or the flight cannot give a vehicle (one line for the user)."""


def told_base(base: Params, mass_kg: float, arm_m: float | None = None, cd_cl_m: float | None = None) -> Params:
    """``base`` with the vehicle's weighed mass (and arm and yaw torque ratio, where given)."""
    for name, v in (("--mass", mass_kg), ("--arm", arm_m), ("--cd-cl", cd_cl_m)):
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise VehicleFitError(f"{name} {v!r}: must be a finite positive number")
    data = params_dict(base)
    data["vehicle"].update(m=float(mass_kg), **({"l": float(arm_m)} if arm_m else {}),
                           **({"cD_cL": float(cd_cl_m)} if cd_cl_m else {}))
    try:
        return params_from_dict(data, source=f"{base.source} with the vehicle told")
    except ParamsError as exc:
        raise VehicleFitError(f"the vehicle told: {exc}") from None


def uncertainties(report: dict[str, Any]) -> dict[str, list[float]]:
    """{field: [value, sigma]} of the identified fields of the vehicle file."""
    return {k: [report[group][name]["value"], report[group][name]["sigma"]] for k, (group, name) in IDENTIFIED.items()}


def check_identified(unc: dict[str, list[float]]) -> None:
    """VehicleFitError naming the quantities this flight did not determine."""
    bad = []
    for k in ("Tmax", "Ixx", "Iyy", "Izz", "motor_tau_s"):
        value, sigma = unc[k]
        floor = MOTOR_TAU_SIGMA_FLOOR_S if k == "motor_tau_s" else 0.0
        if not (math.isfinite(value) and math.isfinite(sigma)) or sigma > max(MAX_REL_SIGMA * abs(value), floor):
            bad.append(f"{k} {value:.4g} +- {sigma:.2g}")
    if bad:
        raise VehicleFitError("this flight does not identify " + ", ".join(bad) + f" (more than {MAX_REL_SIGMA:.0%} "
                              "uncertain): fly the identification flight (quadgen px4 --mission ident, "
                              "docs/vehicle.md)")


def fit_vehicle(log: Path, mass_kg: float, base: Params, arm_m: float | None = None, cd_cl_m: float | None = None,
                window: Window | None = None, name: str = "") -> tuple[VehicleFile, dict[str, Any]]:
    """(the vehicle file's content, identify's report with the uncertainties) for the flight in ``log``."""
    told = told_base(base, mass_kg, arm_m, cd_cl_m)
    try:
        report, text = identify_log(log, window or Window(), told)
    except LogError as exc:
        raise VehicleFitError(str(exc)) from None
    unc = uncertainties(report)
    report["vehicle_uncertainty"] = unc
    check_identified(unc)
    fitted = params_from_dict(tomllib.loads(text), source=f"quadgen vehicle fit {Path(log).name}")
    drag = {k: max(0.0, unc[k][0]) for k in ("drag_xy", "drag_z")}     # the fit's bound is 0; never negative
    return VehicleFile(fitted.vehicle, drag["drag_xy"], drag["drag_z"], name=name, source=str(log)), report
