"""The stages of ``quadgen vehicle fit`` (docs/vehicle.md): identify the vehicle from its log, and the
PX4 parameters that tell quadgen's module and stock PX4's allocator that vehicle."""

from __future__ import annotations

from pathlib import Path

from quadgen.deploy.px4_params import qgc_params_text
from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps
from quadgen.logs.segments import Window
from quadgen.model.params import DEPLOYED, Params, load_controller
from quadgen.model.vehicle_file import load_vehicle_file, vehicle_toml
from quadgen.px4.vehicle import stock_allocation
from quadgen.vehicle.fit import fit_vehicle
from quadgen.vehicle.pipeline import Stage

VEHICLE_FILE = "vehicle.toml"


def identify_stage(log: Path, mass_kg: float, base: Params, arm_m: float | None, cd_cl_m: float | None,
                   window: Window, name: str) -> Stage:
    def run(folder: Path) -> list[str]:
        vf, report = fit_vehicle(log, mass_kg, base, arm_m, cd_cl_m, window, name)
        write_text(folder / "identify.json", dumps(report, indent=2) + "\n")
        write_text(folder / "vehicle_uncertainty.json", dumps(report["vehicle_uncertainty"], indent=2) + "\n")
        write_text(folder / VEHICLE_FILE, vehicle_toml(vf))
        return ["identify.json", "vehicle_uncertainty.json", VEHICLE_FILE]
    return Stage("identify", f"fit the vehicle to {Path(log).name} (quadgen identify, mass {mass_kg:g} kg)", run)


def px4_params_stage(base: Params) -> Stage:
    def run(folder: Path) -> list[str]:
        vehicle = load_vehicle_file(folder / VEHICLE_FILE).params(base)
        told = load_controller(DEPLOYED, vehicle.vehicle)
        write_text(folder / "quadgen.params", qgc_params_text(told, f"{DEPLOYED} told this vehicle"))
        stock = "".join(f"1\t1\t{k}\t{v:.9g}\t{6 if k == 'CA_ROTOR_COUNT' else 9}\n"
                        for k, v in stock_allocation(vehicle).items())
        write_text(folder / "stock_allocation.params",
                   "# stock PX4's allocator and hover thrust for this vehicle (QGroundControl: Parameters, Tools, "
                   "Load from file)\n# Vehicle-Id\tComponent-Id\tName\tValue\tType\n" + stock)
        return ["quadgen.params", "stock_allocation.params"]
    return Stage("px4_params", f"the PX4 parameters: quadgen_rl's {DEPLOYED} told this vehicle, stock's allocator", run)
