"""Vehicle files: every physical property of one vehicle, with units, validated on its own.

A vehicle file is a ``[vehicle]`` table that states the vehicle completely (nothing is taken from the
paper's defaults), either alone in a TOML file or as the ``[vehicle]`` table of a parameter file::

    [vehicle]
    name = "myquad"        # optional, a label
    m = 1.2                # kg
    l = 0.225              # arm, centre to rotor, m
    Ixx = 0.0131           # kg m^2
    Iyy = 0.0131
    Izz = 0.0234
    Tmax = 8.43            # maximum thrust of one motor, N
    cD_cL = 0.0237         # yaw torque per unit thrust (eq 5), m
    b = 3.1427e-7          # thrust coefficient T = b Omega^2, N s^2
    motor_tau_s = 0.05     # first-order motor time constant (eq M1), s; 0 = no lag
    drag_xy = 0.15         # linear rotor drag in the body xy plane, 1/s
    drag_z = 0.05          # along body z, 1/s

Optional keys: ``g`` (m/s^2, 9.81), ``quadratic_pwm`` (false), ``max_torque`` and ``k_motor`` (table 3,
unused by the model) and ``[vehicle.mass_distribution]`` (the paper's, informational) default to the
shipped values.  Each error is one line naming the file and the key: a missing property (with its
meaning and unit), an unknown key, a value that is not a finite number, and an absurd one (outside
:data:`BOUNDS`, the bounds of a multicopter in SI units: they catch grams for kilograms, a time
constant in milliseconds, an inertia in g cm^2), as well as every check of a parameter file (the
triangle inequality of the inertia, 4 Tmax above the weight).

:meth:`VehicleFile.params` puts the vehicle into a parameter set (the controller's model and the
simulated vehicle alike); the drag is not a field of the model (a scenario's or a plant file's,
docs/robustness.md): :attr:`VehicleFile.drag_xy` and :attr:`VehicleFile.drag_z` carry it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Final

import tomli_w

from quadgen.model.params import Params, ParamsError, Vehicle, load_params, params_from_dict, read_toml

__all__ = ["BOUNDS", "REQUIRED", "VehicleFile", "VehicleFileError", "load_vehicle_file", "vehicle_from_table",
           "vehicle_toml"]


class VehicleFileError(ParamsError):
    """A vehicle file is missing a property, or one is not a number or absurd (the message says which)."""


#: The properties a vehicle file must state: (meaning, unit).
REQUIRED: Final[dict[str, tuple[str, str]]] = {
    "m": ("total mass", "kg"),
    "l": ("arm length, centre to rotor", "m"),
    "Ixx": ("inertia about body x", "kg m^2"),
    "Iyy": ("inertia about body y", "kg m^2"),
    "Izz": ("inertia about body z", "kg m^2"),
    "Tmax": ("maximum thrust of one motor", "N"),
    "cD_cL": ("yaw torque per unit thrust difference (eq 5)", "m"),
    "b": ("thrust coefficient T = b Omega^2", "N s^2"),
    "motor_tau_s": ("first-order motor time constant (eq M1; 0 = no lag)", "s"),
    "drag_xy": ("linear rotor drag in the body xy plane", "1/s"),
    "drag_z": ("linear rotor drag along body z", "1/s"),
}
#: Keys a vehicle file may leave out (the shipped values): (meaning, unit).
OPTIONAL: Final[dict[str, tuple[str, str]]] = {
    "name": ("a label", ""), "g": ("gravitational acceleration", "m/s^2"),
    "quadratic_pwm": ("PWM = 1000 + 1000 sqrt(T/Tmax) instead of the linear map", ""),
    "max_torque": ("maximum body torque (table 3; unused)", "N m"), "k_motor": ("motor constant (table 3; unused)", ""),
    "mass_distribution": ("the paper's mass-distribution data (table 3; informational)", ""),
}
#: Plausible range (low, high, low included) of each number for a multicopter, SI units.
BOUNDS: Final[dict[str, tuple[float, float, bool]]] = {
    "m": (0.0, 500.0, False), "l": (0.0, 5.0, False), "Tmax": (0.0, 5000.0, False),
    "Ixx": (0.0, 500.0, False), "Iyy": (0.0, 500.0, False), "Izz": (0.0, 500.0, False),
    "cD_cL": (0.0, 1.0, False), "b": (0.0, 1.0, False), "motor_tau_s": (0.0, 1.0, True),
    "drag_xy": (0.0, 10.0, True), "drag_z": (0.0, 10.0, True), "g": (1.0, 30.0, False),
    "max_torque": (0.0, 1e4, False), "k_motor": (0.0, 1e3, False),
}
#: Largest thrust-to-weight ratio 4 Tmax / (m g) taken for real (above it a unit is wrong).
MAX_THRUST_TO_WEIGHT: Final[float] = 20.0
#: Largest inertia relative to m l^2: all the mass at twice the arm gives 4 (2 on a principal axis of
#: the plane, 4 about z); above it a unit is wrong.
MAX_INERTIA_RATIO: Final[float] = 4.0


@dataclass(frozen=True)
class VehicleFile:
    """One vehicle: the model's :class:`~quadgen.model.params.Vehicle` and its rotor drag (1/s)."""

    vehicle: Vehicle
    drag_xy: float
    drag_z: float
    name: str = ""
    source: str = "<vehicle>"

    def params(self, base: Params | None = None) -> Params:
        """``base`` (default the shipped parameters: gains, rates, task) with this vehicle, validated
        (ParamsError where the two do not fit together)."""
        data = asdict(base if base is not None else load_params())
        data.pop("source", None)
        data["vehicle"] = asdict(self.vehicle)
        return params_from_dict(data, source=self.source)


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise VehicleFileError(f"{where}'vehicle.{key}' must be a finite number ({_unit(key)}), got {value!r}")
    return float(value)


def _unit(key: str) -> str:
    meaning, unit = REQUIRED.get(key) or OPTIONAL[key]
    return f"{meaning}, {unit}" if unit else meaning


def _check_bounds(where: str, values: dict[str, float]) -> None:
    for key, (lo, hi, closed) in BOUNDS.items():
        if key not in values:
            continue
        v = values[key]
        if not ((lo <= v if closed else lo < v) and v <= hi):
            raise VehicleFileError(f"{where}'vehicle.{key}' = {v:g} is absurd for a multicopter: expected "
                                   f"{'[' if closed else '('}{lo:g}, {hi:g}] ({_unit(key)})")
    m, l, g = values["m"], values["l"], values.get("g", 9.81)
    ratio = 4 * values["Tmax"] / (m * g)
    if ratio > MAX_THRUST_TO_WEIGHT:
        raise VehicleFileError(f"{where}'vehicle.Tmax' = {values['Tmax']:g} N: a thrust-to-weight ratio of "
                               f"{ratio:.3g} (4 Tmax / m g) is absurd (at most {MAX_THRUST_TO_WEIGHT:g}); "
                               "is the mass in kg and the thrust in N?")
    for key in ("Ixx", "Iyy", "Izz"):
        r = values[key] / (m * l * l)
        if r > MAX_INERTIA_RATIO:
            raise VehicleFileError(f"{where}'vehicle.{key}' = {values[key]:g} kg m^2 is {r:.3g} m l^2: absurd for "
                                   f"a {m:g} kg vehicle with a {l:g} m arm (at most {MAX_INERTIA_RATIO:g} m l^2)")


def vehicle_from_table(table: Any, source: str = "<vehicle>") -> VehicleFile:
    """A validated :class:`VehicleFile` from a ``[vehicle]`` table (VehicleFileError, one line)."""
    where = f"{source}: " if source else ""
    if not isinstance(table, dict):
        raise VehicleFileError(f"{where}'vehicle' must be a table of the vehicle's properties, got {table!r}")
    unknown = [k for k in table if k not in REQUIRED and k not in OPTIONAL]
    if unknown:
        raise VehicleFileError(f"{where}unknown key 'vehicle.{unknown[0]}' (valid keys: "
                               f"{', '.join([*REQUIRED, *OPTIONAL])})")
    missing = [k for k in REQUIRED if k not in table]
    if missing:
        k = missing[0]
        more = f" (and {', '.join(missing[1:])})" if len(missing) > 1 else ""
        raise VehicleFileError(f"{where}a vehicle file states every property: 'vehicle.{k}' ({_unit(k)}) is "
                               f"missing{more}")
    name = table.get("name", "")
    if not isinstance(name, str):
        raise VehicleFileError(f"{where}'vehicle.name' must be a string, got {name!r}")
    numbers = {k: _number(where, k, v) for k, v in table.items()
               if k not in ("name", "quadratic_pwm", "mass_distribution")}
    _check_bounds(where, numbers)
    model = {k: v for k, v in table.items() if k not in ("name", "drag_xy", "drag_z")}
    try:
        params = params_from_dict({"vehicle": model}, source=source)
    except ParamsError as exc:
        raise VehicleFileError(f"{where}{exc}") from None
    return VehicleFile(vehicle=params.vehicle, drag_xy=numbers["drag_xy"], drag_z=numbers["drag_z"], name=name,
                       source=source)


def load_vehicle_file(path: str | Path) -> VehicleFile:
    """The vehicle of a vehicle file, or of a parameter file's complete ``[vehicle]`` table."""
    path = Path(path)
    data = read_toml(path, "vehicle file", VehicleFileError)
    if "vehicle" not in data:
        raise VehicleFileError(f"{path}: a vehicle file needs a [vehicle] table (the vehicle's properties)")
    return vehicle_from_table(data["vehicle"], source=str(path))


def vehicle_toml(vf: VehicleFile) -> str:
    """The vehicle file of ``vf``: every property, with its unit in a comment; read back equal."""
    v = asdict(vf.vehicle)
    lines = [f"# quadgen vehicle file{f' {vf.name!r}' if vf.name else ''}: every physical property, SI units "
             "(quadgen/model/vehicle_file.py).", "[vehicle]"]
    if vf.name:
        lines.append(tomli_w.dumps({"name": vf.name}).strip())
    values = {**{f.name: v[f.name] for f in fields(Vehicle) if f.name != "mass_distribution"},
              "drag_xy": vf.drag_xy, "drag_z": vf.drag_z}
    for key in [*REQUIRED, *(k for k in values if k not in REQUIRED)]:
        value = values[key]
        text = ("true" if value else "false") if isinstance(value, bool) else repr(float(value))
        lines.append(f"{key} = {text}".ljust(27) + f" # {_unit(key)}")
    lines += ["", "[vehicle.mass_distribution]", tomli_w.dumps(v["mass_distribution"]).strip()]
    return "\n".join(lines) + "\n"
