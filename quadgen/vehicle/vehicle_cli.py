"""``quadgen vehicle fit LOG --mass KG --out DIR``: a vehicle file and its PX4 parameters from one
flight log (docs/vehicle.md); resumable, one line per stage with its time."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from quadgen.io.atomic import OutputError
from quadgen.io.cli_options import add_params_option
from quadgen.io.outputs import check_output_dir
from quadgen.logs import integrity
from quadgen.logs.errors import LogError
from quadgen.logs.reader import open_log
from quadgen.logs.segments import Window, add_window_args
from quadgen.model.params import ParamsError, load_params
from quadgen.px4 import firmware as fw
from quadgen.px4.tree import Px4Tree, TreeError
from quadgen.vehicle.fit import VehicleFitError
from quadgen.vehicle.pipeline import run_pipeline
from quadgen.vehicle.stages import (
    EXPORT_DIR,
    MARGINS_FILE,
    agent_stage,
    base_controller,
    export_stage,
    firmware_stage,
    identify_stage,
    margins_stage,
    px4_params_stage,
    sitl_stage,
    static_stage,
)

__all__ = ["vehicle_main"]


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="quadgen vehicle", description="Your vehicle, end to end: from a flight log "
                                "to the files that fly it (docs/vehicle.md).")
    sub = p.add_subparsers(dest="stage", required=True)
    fit = sub.add_parser("fit", help="identify the vehicle from a log of stock PX4 flying it; write the vehicle "
                                     "file and the PX4 parameters into DIR (resumable)")
    fit.add_argument("log", type=Path, help="the flight log (.ulg, SDLOG_PROFILE with system identification; "
                                           "quadgen px4 --mission ident flies one in SIH)")
    fit.add_argument("--mass", type=float, required=True, help="the vehicle's mass as weighed (kg)")
    fit.add_argument("--arm", type=float, default=None, help="centre to rotor (m; default the base parameters')")
    fit.add_argument("--cd-cl", type=float, default=None, help="yaw torque per newton of thrust (m; default the "
                                                                "base parameters')")
    fit.add_argument("--name", default="", help="a name for the vehicle file")
    add_params_option(fit, note="the base of the vehicle: its gains and rates")
    fit.add_argument("--out", type=Path, required=True, metavar="DIR", help="the vehicle's folder")
    fit.add_argument("--static", action="store_true",
                     help="also search the static optimum of every gain of the deployed controller for this vehicle "
                          "(quadgen optimize-gains --all-gains at the identified motor lag and +2 sigma; minutes): "
                          "static_optimum.toml and its quadgen_static_optimum.params")
    fit.add_argument("--agent", action="store_true",
                     help="also train the agent for this vehicle (the robust recipe on the deployed controller told "
                          "it, around its static optimum with --static; the motor lag randomised over its identified "
                          "range; minutes) and export its flight C, "
                          "which the --px4 stages then build")
    fit.add_argument("--px4", type=Path, default=None, metavar="OUT",
                     help="a px4-tree OUT folder: also build quadgen's module into its SITL (and --board images)")
    fit.add_argument("--board", nargs="+", default=[], metavar="CONFIG",
                     help=f"with --px4: NuttX images with quadgen_rl for these boards (known: {', '.join(fw.BOARDS)})")
    add_window_args(fit)
    integrity.add_force_arg(fit)
    return p.parse_args(list(argv))


def vehicle_main(argv: Sequence[str]) -> int:
    """Entry of ``quadgen vehicle``: 0 done, 1 done but the deployed controller misses its loop margins on
    this vehicle (margins.json), 2 bad input (one line)."""
    a = _parse(argv)
    say = lambda s: print(f"quadgen vehicle: {s}", flush=True)  # noqa: E731
    try:
        base = load_params(a.params)
        check_output_dir(a.out)
        if not a.log.is_file():
            raise LogError(f"{a.log}: no such log file")
        integrity.check(open_log(a.log), a.force)  # a damaged log is refused, as quadgen identify does
        stages = [identify_stage(a.log, a.mass, base, a.arm, a.cd_cl, Window(a.t_from, a.t_to), a.name),
                  margins_stage(base), px4_params_stage(base)]
        if a.static:
            stages.append(static_stage(base))
        if a.agent:
            stages += [agent_stage(base, a.static), export_stage(a.static)]
        if a.board and a.px4 is None:
            raise VehicleFitError("--board needs --px4 OUT (the PX4 tree to build in)")
        if a.px4 is not None:
            tree = Px4Tree(a.px4)
            boards = [fw.board(b).config for b in a.board]
            stages += [sitl_stage(tree, say), *(firmware_stage(tree, b, say, a.static) for b in boards)]
        params_file, qgc_file = base_controller(a.static)
        deploy = {"params": params_file, "qgc_params": qgc_file} | ({"generated": EXPORT_DIR} if a.agent else {})
        state = run_pipeline(a.out, stages, say, deploy)
    except (VehicleFitError, LogError, ParamsError, OutputError, TreeError, fw.FirmwareError) as exc:
        print(f"quadgen vehicle: error: {exc}", file=sys.stderr)
        return 2
    margins = json.loads((a.out / MARGINS_FILE).read_text())
    if not margins["meets_requirement"]:
        print(f"quadgen vehicle: WARNING: the {margins['controller']} controller does not keep "
              f"{margins['requirement']['gain_margin_db']:g} dB / {margins['requirement']['phase_margin_deg']:g} deg "
              f"on this vehicle at a motor lag of {margins['checked_at_s']:.3f} s ({margins['limited_by']}); "
              "see margins.json before flying", file=sys.stderr)
    print(f"quadgen vehicle: {a.out} ready ({state['total_wall_s']} s of stages): vehicle.toml, "
          f"{state['deploy']['qgc_params']} "
          "(QGroundControl: Parameters, Tools, Load from file)")
    return 0 if margins["meets_requirement"] else 1


if __name__ == "__main__":
    sys.exit(vehicle_main(sys.argv[1:]))
