"""The stages of ``quadgen vehicle fit`` (docs/vehicle.md): identify the vehicle from its log, check the
deployed controller's loop margins on it, the PX4 parameters that tell quadgen's module and stock
PX4's allocator that vehicle, and with a PX4 tree the module built for SITL and NuttX boards."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

import tomli_w

from quadgen.analysis.motor_lag import MIN_GM_DB, MIN_PM_DEG, max_motor_tau, tau_check
from quadgen.deploy.px4_params import qgc_params_text, qgc_text
from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps
from quadgen.logs.segments import Window
from quadgen.model.params import DEPLOYED, Params, load_controller, load_params
from quadgen.model.vehicle_file import load_vehicle_file, vehicle_toml
from quadgen.px4 import firmware as fw
from quadgen.px4.firmware_run import build_board
from quadgen.px4.tree import EXPORTED_C, MODULE_BUILD, PX4_APP, Px4Tree, TreeError, generated_args
from quadgen.px4.vehicle import stock_allocation
from quadgen.rl.config import shipped_configs
from quadgen.sim.conditions.gains_file import save_gains
from quadgen.sim.conditions.params_record import params_dict, params_toml
from quadgen.sim.learning.rewards import PAIRED_POSITION_REWARD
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


#: The agent stages' files: the deployed controller told this vehicle (the training's --params), the
#: training config, the run, and the exported C set the module is built from.
CONTROLLER_FILE = "controller.toml"
WARM_START_FILE = "warm_start_gains.toml"
TRAIN_CONFIG = "train_config.toml"
TRAIN_DIR = "agent"
EXPORT_DIR = "export"
#: The plant the static optimum is searched in: the one that orders the controllers as SIH does.
STATIC_SCENARIO = "sih_estimator"
#: The robust recipe (configs/robust.toml) at the length the shipped agent was trained for
#: (bench/results/robust_training.json).
AGENT_RECIPE, AGENT_EPISODES = "robust", 112


def _quadgen(args: list[str], what: str) -> None:
    """Run ``quadgen ARGS`` as its own process (its output shown as it comes); VehicleFitError if it fails."""
    rc = subprocess.run([sys.executable, "-m", "quadgen", *args], check=False).returncode
    if rc != 0:
        raise VehicleFitError(f"{what} failed (quadgen {args[0]} exited {rc}; its message is above)")


def base_controller(on_static: bool) -> tuple[str, str]:
    """The controller file the agent trains around and is exported for, and its QG_* parameters: the
    static optimum's (STATIC_FILE) when the fit searched it, else the deployed controller told the
    vehicle (CONTROLLER_FILE, quadgen.params)."""
    return (STATIC_FILE, STATIC_PARAMS) if on_static else (CONTROLLER_FILE, "quadgen.params")


def agent_stage(base: Params, on_static: bool = False) -> Stage:
    """The robust recipe retrained for this vehicle around the controller of :func:`base_controller` (its
    gains the neutral action: the static optimum's with ``on_static``, else the deployed controller's
    told the vehicle), the motor lag randomised over the identified value +- LAG_SIGMAS sigma, the rest
    of the recipe's randomisation (wind, mass +-20 %, inertia +-30 %, trajectories) as shipped, and the
    paired reward of the position error (the deployed controller is judged on its position, the paper's
    on its attitude); best.pt as ``quadgen train`` chooses it (on the position RMSE)."""
    def run(folder: Path) -> list[str]:
        told = write_told(folder, base)
        around = base_controller(on_static)[0]
        start = load_params(folder / around) if on_static else told
        # the warm start: the controller's own gains (action 0), as the shipped agent starts from its set
        save_gains(folder / WARM_START_FILE, start.gains.to_vector(), f"{DEPLOYED} told this vehicle"
                   + (" with its static optimum" if on_static else ""))
        tau, sigma = json.loads((folder / "vehicle_uncertainty.json").read_text())["motor_tau_s"]
        cfg = tomllib.loads(shipped_configs()[AGENT_RECIPE].read_text())
        cfg["randomize"]["motor_tau_s"] = [round(max(0.0, tau - LAG_SIGMAS * sigma), 4),
                                           round(tau + LAG_SIGMAS * sigma, 4)]
        write_text(folder / TRAIN_CONFIG, tomli_w.dumps(cfg))
        _quadgen(["train", "--config", str(folder / TRAIN_CONFIG), "--params", str(folder / around),
                  "--init-gains", str(folder / WARM_START_FILE),
                  "--reward", PAIRED_POSITION_REWARD, "--seed", "0", "--episodes", str(AGENT_EPISODES),
                  "--out", str(folder / TRAIN_DIR), "--force", "--no-progress"], "training the agent")
        return [CONTROLLER_FILE, WARM_START_FILE, TRAIN_CONFIG, f"{TRAIN_DIR}/best.pt"]
    base_name = "its static optimum" if on_static else f"the {DEPLOYED} controller told it"
    return Stage("agent", f"the agent trained for this vehicle ({AGENT_RECIPE} recipe on position, {AGENT_EPISODES} "
                          f"episodes, around {base_name})", run)


#: The static optimum's files: the deployed controller told this vehicle with every gain searched, and
#: its QG_* parameters.
STATIC_FILE, STATIC_PARAMS = "static_optimum.toml", "quadgen_static_optimum.params"


def write_told(folder: Path, base: Params) -> Params:
    """The deployed controller told this vehicle, written as CONTROLLER_FILE (what the static optimum
    starts from and the agent trains and is exported for)."""
    told = load_controller(DEPLOYED, load_vehicle_file(folder / VEHICLE_FILE).params(base).vehicle)
    head = (f"# The {DEPLOYED} controller told this vehicle ({VEHICLE_FILE}): what its static optimum starts "
            "from and its agent trains and is exported for, every field written out.\n")
    write_text(folder / CONTROLLER_FILE, head + tomli_w.dumps(params_dict(told)))
    return told


def static_stage(base: Params) -> Stage:
    """The static optimum for this vehicle: ``quadgen optimize-gains --all-gains`` (every gain of the deployed
    controller told it, on the position error of the square and the circle, in SIH's estimator noise,
    at the identified motor lag and at its +LAG_SIGMAS sigma, the loop margins held there and the effort
    limited), and its QG_* parameters for QGroundControl."""
    def run(folder: Path) -> list[str]:
        write_told(folder, base)
        tau, sigma = json.loads((folder / "vehicle_uncertainty.json").read_text())["motor_tau_s"]
        lags = f"{max(tau, 0.0):.4f},{tau + LAG_SIGMAS * sigma:.4f}"
        _quadgen(["optimize-gains", "--all-gains", "--params", str(folder / CONTROLLER_FILE), "--scenario",
                  STATIC_SCENARIO, "--lags", lags, "--out", str(folder / STATIC_FILE)], "the static optimum")
        best = load_params(folder / STATIC_FILE)
        write_text(folder / STATIC_PARAMS, qgc_params_text(best, f"{DEPLOYED} with its static optimum for this "
                                                                  "vehicle"))
        return [CONTROLLER_FILE, STATIC_FILE, STATIC_PARAMS]
    return Stage("static", f"the static optimum of every gain of the {DEPLOYED} controller for this vehicle "
                           "(quadgen optimize-gains --all-gains)", run)


def export_stage(on_static: bool = False) -> Stage:
    """The deployable C of the vehicle's agent (``quadgen export``) that the module stages build from, for
    the controller it was trained around (:func:`base_controller`)."""
    def run(folder: Path) -> list[str]:
        out = folder / EXPORT_DIR
        _quadgen(["export", str(folder / TRAIN_DIR / "best.pt"), "--params",
                  str(folder / base_controller(on_static)[0]), "--out", str(out)], "exporting the agent")
        return [f"{EXPORT_DIR}/{f}" for f in EXPORTED_C]
    return Stage("export", "the flight C with this vehicle's agent baked in (quadgen export)", run)


def _exported(folder: Path) -> Path | None:
    """The vehicle's exported C set when the agent stages made one (else the package's generated/c)."""
    out = folder / EXPORT_DIR
    return out if all((out / f).is_file() for f in EXPORTED_C) else None


def sitl_stage(tree: Px4Tree, say: Callable[[str], None] = print) -> Stage:
    """quadgen's PX4 module built into PX4 SITL (the tree's build/sitl_qg, as ``quadgen px4``), to fly the
    vehicle in SIH (``quadgen px4 --params DIR/params.toml``; ``--generated DIR/export`` with the
    vehicle's agent).  Without the agent stages the image is the same for every vehicle: the vehicle is
    the QG_* parameters of quadgen.params, read at run time."""
    def run(folder: Path) -> list[str]:
        exported = _exported(folder)
        b = tree.build(tree.src / "build" / MODULE_BUILD, PX4_APP, say, cmake_args=generated_args(exported))
        (folder / FIRMWARE_DIR).mkdir(parents=True, exist_ok=True)
        if not b.ok:
            raise VehicleFitError(f"the SITL module build failed ({'; '.join(b.errors[:2]) or 'see ' + str(b.log)})")
        rec = {"build_dir": b.build_dir.name, "px4": tree.version(b.build_dir), "seconds": round(b.seconds, 1),
               "warnings": len(b.warnings), "module_c": f"{EXPORT_DIR}/" if exported else "generated/c"}
        write_text(folder / FIRMWARE_DIR / "sitl.json", dumps(rec, indent=2) + "\n")
        return [f"{FIRMWARE_DIR}/sitl.json"]
    return Stage("sitl", "quadgen's PX4 module built for SITL (px4_sitl_default + quadgen_rl)", run)


def firmware_stage(tree: Px4Tree, board: str, say: Callable[[str], None] = print, on_static: bool = False) -> Stage:
    """A complete NuttX image of ``board`` with quadgen_rl (``quadgen px4 firmware``, without the stock
    image beside it) and this vehicle's QG_* parameters (:func:`base_controller`), under DIR/firmware/BOARD."""
    def run(folder: Path) -> list[str]:
        b = fw.board(board)
        text = (folder / base_controller(on_static)[1]).read_text()
        try:
            row = build_board(tree, b, folder / FIRMWARE_DIR, None, text, no_stock=True, say=say,
                              generated_c=_exported(folder))
        except (fw.FirmwareError, TreeError, OSError) as exc:
            raise VehicleFitError(f"the {board} build failed: {exc}") from None
        out = f"{FIRMWARE_DIR}/{b.config}"
        write_text(folder / out / "row.json", dumps(row, indent=2) + "\n")
        return [f"{out}/quadgen_{b.config}.px4", f"{out}/quadgen.params", f"{out}/row.json"]
    return Stage(f"firmware_{board}", f"the NuttX image for {board} with quadgen_rl (quadgen px4 firmware)", run)
