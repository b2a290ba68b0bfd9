"""The stages of ``quadgen vehicle fit`` (docs/vehicle.md): identify the vehicle from its log, check the
deployed controller's loop margins on it, the PX4 parameters that tell quadgen's module and stock
PX4's allocator that vehicle, and with a PX4 tree the module built for SITL and NuttX boards."""

from __future__ import annotations

import json
from pathlib import Path

from quadgen.analysis.motor_lag import MIN_GM_DB, MIN_PM_DEG, max_motor_tau, tau_check
from quadgen.deploy.px4_params import qgc_params_text, qgc_text
from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps
from quadgen.logs.segments import Window
from quadgen.model.params import DEPLOYED, Params, load_controller
from quadgen.model.vehicle_file import load_vehicle_file, vehicle_toml
from quadgen.px4 import firmware as fw
from quadgen.px4.firmware_run import build_board
from quadgen.px4.tree import MODULE_BUILD, PX4_APP, Px4Tree, TreeError
from quadgen.px4.vehicle import stock_allocation
from quadgen.sim.conditions.params_record import params_toml
from quadgen.vehicle.fit import VehicleFitError, fit_vehicle
from quadgen.vehicle.pipeline import Stage

VEHICLE_FILE = "vehicle.toml"
PARAMS_FILE = "params.toml"


def identify_stage(log: Path, mass_kg: float, base: Params, arm_m: float | None, cd_cl_m: float | None,
                   window: Window, name: str) -> Stage:
    def run(folder: Path) -> list[str]:
        vf, report = fit_vehicle(log, mass_kg, base, arm_m, cd_cl_m, window, name)
        write_text(folder / "identify.json", dumps(report, indent=2) + "\n")
        write_text(folder / "vehicle_uncertainty.json", dumps(report["vehicle_uncertainty"], indent=2) + "\n")
        write_text(folder / VEHICLE_FILE, vehicle_toml(vf))
        write_text(folder / PARAMS_FILE, params_toml(vf.params(base)))    # --params of any command
        return ["identify.json", "vehicle_uncertainty.json", VEHICLE_FILE, PARAMS_FILE]
    return Stage("identify", f"fit the vehicle to {Path(log).name} (quadgen identify, mass {mass_kg:g} kg)", run)


def px4_params_stage(base: Params) -> Stage:
    def run(folder: Path) -> list[str]:
        vehicle = load_vehicle_file(folder / VEHICLE_FILE).params(base)
        told = load_controller(DEPLOYED, vehicle.vehicle)
        write_text(folder / "quadgen.params", qgc_params_text(told, f"{DEPLOYED} told this vehicle"))
        write_text(folder / "stock_allocation.params",
                   qgc_text(stock_allocation(vehicle), "stock PX4's allocator and hover thrust for this vehicle",
                            int_names=("CA_ROTOR_COUNT",)))
        return ["quadgen.params", "stock_allocation.params"]
    return Stage("px4_params", f"the PX4 parameters: quadgen_rl's {DEPLOYED} told this vehicle, stock's allocator", run)


#: Standard deviations above the identified motor lag the margins must still hold at.
LAG_SIGMAS = 2.0
MARGINS_FILE = "margins.json"


def margins_stage(base: Params) -> Stage:
    """The deployed controller told this vehicle, linearised at hover (quadgen linearize): does it keep
    6 dB / 45 deg on every loop at the identified motor lag plus LAG_SIGMAS sigma, and up to which lag."""
    def run(folder: Path) -> list[str]:
        told = load_controller(DEPLOYED, load_vehicle_file(folder / VEHICLE_FILE).params(base).vehicle)
        tau, sigma = json.loads((folder / "vehicle_uncertainty.json").read_text())["motor_tau_s"]
        upper = tau + LAG_SIGMAS * sigma
        ok, why = tau_check("hover", told, None, "margins")(upper)
        rec = {"controller": DEPLOYED, "motor_tau_s": tau, "motor_tau_sigma_s": sigma, "checked_at_s": upper,
               "requirement": {"gain_margin_db": MIN_GM_DB, "phase_margin_deg": MIN_PM_DEG},
               "meets_requirement": ok, "limited_by": why,
               "max_motor_tau": {c: max_motor_tau("hover", told, criterion=c).as_dict()
                                 for c in ("margins", "stability")}}
        write_text(folder / MARGINS_FILE, dumps(rec, indent=2) + "\n")
        return [MARGINS_FILE]
    return Stage("margins", f"the {DEPLOYED} controller's loop margins on this vehicle (quadgen linearize)", run)


#: Where the module builds of a vehicle folder go, and their record.
FIRMWARE_DIR = "firmware"


def sitl_stage(tree: Px4Tree) -> Stage:
    """quadgen's PX4 module built into PX4 SITL (the tree's build/sitl_qg, as ``quadgen px4``), to fly the
    vehicle in SIH (``quadgen px4 --params DIR/params.toml``).  The image is the same for every vehicle:
    the vehicle is the QG_* parameters of quadgen.params, read at run time."""
    def run(folder: Path) -> list[str]:
        b = tree.build(tree.src / "build" / MODULE_BUILD, PX4_APP)
        if not b.ok:
            raise VehicleFitError(f"the SITL module build failed ({'; '.join(b.errors[:2]) or 'see ' + str(b.log)})")
        rec = {"build_dir": b.build_dir.name, "px4": tree.version(b.build_dir), "seconds": round(b.seconds, 1),
               "warnings": len(b.warnings)}
        write_text(folder / FIRMWARE_DIR / "sitl.json", dumps(rec, indent=2) + "\n")
        return [f"{FIRMWARE_DIR}/sitl.json"]
    return Stage("sitl", "quadgen's PX4 module built for SITL (px4_sitl_default + quadgen_rl)", run)


def firmware_stage(tree: Px4Tree, board: str) -> Stage:
    """A complete NuttX image of ``board`` with quadgen_rl (``quadgen px4 firmware``, without the stock
    image beside it) and this vehicle's quadgen.params, under DIR/firmware/BOARD."""
    def run(folder: Path) -> list[str]:
        b = fw.board(board)
        text = (folder / "quadgen.params").read_text()
        try:
            row = build_board(tree, b, folder / FIRMWARE_DIR, None, text, no_stock=True)
        except (fw.FirmwareError, TreeError, OSError) as exc:
            raise VehicleFitError(f"the {board} build failed: {exc}") from None
        out = f"{FIRMWARE_DIR}/{b.config}"
        write_text(folder / out / "row.json", dumps(row, indent=2) + "\n")
        return [f"{out}/quadgen_{b.config}.px4", f"{out}/quadgen.params", f"{out}/row.json"]
    return Stage(f"firmware_{board}", f"the NuttX image for {board} with quadgen_rl (quadgen px4 firmware)", run)
