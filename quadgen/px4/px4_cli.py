"""``quadgen px4``: build quadgen's PX4 module into a PX4 v1.14 tree and fly it and stock PX4 in
SITL + SIH (quadgen.px4.benchmark; docs/px4_sih.md)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from quadgen.deploy.px4_params import qgc_params_text
from quadgen.io.atomic import OutputError, write_text
from quadgen.io.cli_options import add_params_option
from quadgen.io.jsonout import dumps
from quadgen.io.outputs import check_output_file
from quadgen.model.params import CONTROLLERS, DEPLOYED, ParamsError, load_controller, load_params
from quadgen.px4 import firmware as fw
from quadgen.px4.benchmark import run_benchmark, run_matrix_command
from quadgen.px4.cells import CONTROLLER_CHOICES, STOCK_AUTOTUNE
from quadgen.px4.firmware_record import merge_record, read_check_report
from quadgen.px4.firmware_run import build_board
from quadgen.px4.matrix import DEFAULT_MATRIX
from quadgen.px4.missions import MISSIONS
from quadgen.px4.tree import MODULE_BUILD, PX4_APP, Px4Tree, TreeError


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="quadgen px4", description="Build quadgen's PX4 module into a PX4 v1.14 tree and fly it and stock "
                                        "PX4 in SITL + SIH, side by side (docs/px4_sih.md). `quadgen px4 firmware "
                                        "--help`: complete NuttX images for Pixhawk boards (docs/firmware_px4.md).")
    p.add_argument("--px4", type=Path, default=os.environ.get("PX4_DIR") or None,
                   help="the px4-tree OUT folder (OUT/px4, OUT/env.sh, OUT/venv); default $PX4_DIR")
    p.add_argument("--controller", nargs="+", default=None, choices=(*CONTROLLER_CHOICES, STOCK_AUTOTUNE),
                   help="what flies (instead of --gains/--stock): stock (PX4's own chain), stock_autotune (the same "
                        "with the gains of --autotuned), agent (the baked actor), or quadgen's named controllers "
                        f"with the actor off ({', '.join(CONTROLLERS)})")
    p.add_argument("--autotuned", type=Path, default=None, metavar="FILE",
                   help="the .params file of PX4's autotune (what --mission autotune writes) that stock_autotune "
                        "flies with")
    p.add_argument("--autotune-out", type=Path, default=None, metavar="FILE",
                   help="with --mission autotune: where the gains PX4's autotune found go (a QGroundControl "
                        ".params file; default beside --out)")
    p.add_argument("--gains", default="both", choices=("manual", "agent", "both", "none"),
                   help="quadgen runs: manual gains (actor off), the baked agent, both (default), or none")
    p.add_argument("--stock", action="store_true", help="also fly stock PX4 (its own controllers) on each lag")
    p.add_argument("--lag", type=float, nargs="+", default=[0.005, 0.05], help="SIH motor time constants (s)")
    p.add_argument("--out", type=Path, default=None,
                   help="result JSON (default px4_sih.json in this folder; px4_vs_stock.json with --matrix)")
    add_params_option(p)
    p.add_argument("--radius", type=float, default=None, help="circle radius (m), default the task's")
    p.add_argument("--build-dir", type=Path, default=None,
                   help=f"module SITL build (default OUT/px4/build/{MODULE_BUILD})")
    p.add_argument("--no-build", action="store_true", help="fly the module build as it is")
    p.add_argument("--generated", type=Path, default=None, metavar="DIR",
                   help="build the module from this exported C set (`quadgen export CHECKPOINT --out DIR`: e.g. "
                        "an agent trained for your vehicle) instead of the package's generated/c")
    p.add_argument("--no-sitl", action="store_true", help="skip the quadgen sitl comparison")
    p.add_argument("--sitl-only", action="store_true",
                   help="no PX4: fly the quadgen sitl side again and recompute the comparison of the SIH runs "
                        "already in --out")
    p.add_argument("--repeat", type=int, default=1, help="fly each configuration N times (SIH runs differ)")
    p.add_argument("--feedforward", default="full", choices=("full", "velocity", "none"),
                   help="what the circle's setpoints carry besides position (default full: velocity and acceleration)")
    p.add_argument("--hold", type=float, default=6.0, help="seconds in Hold (default 6)")
    p.add_argument("--speed", type=float, default=None,
                   help="PX4_SIM_SPEED_FACTOR (default 1; with --matrix the matrix file's)")
    p.add_argument("--instance", type=int, default=0, help="PX4 instance (MAVLink udp 14540+N)")
    p.add_argument("--mission", default="circle", choices=tuple(MISSIONS),
                   help="what PX4 flies: " + "; ".join(f"{m.name}: {m.description}" for m in MISSIONS.values())
                   + " (quadgen sitl flies the circle alongside)")
    p.add_argument("--matrix", nargs="?", const=str(DEFAULT_MATRIX), default=None, metavar="FILE",
                   help="fly the whole comparison matrix (missions x vehicles x controllers, N runs a cell; default "
                        "the shipped px4_matrix.toml) unattended into --out and its _runs/ folder; resumes where "
                        "an interrupted one stopped")
    p.add_argument("--record-only", action="store_true",
                   help="with --matrix: fly nothing, write the record (and figure) of the runs already flown")
    p.add_argument("--write-params", type=Path, default=None, metavar="FILE",
                   help="write the QG_* parameters of the controller (the first quadgen one of --controller, "
                        "default the deployed one; told the vehicle of --params if given) as a QGroundControl "
                        "parameter file and exit (no PX4 needed)")
    p.add_argument("--sih", nargs="+", default=None, metavar="NAME=VALUE",
                   help="SIH parameters of the flown vehicle that the controllers are not told, for every run "
                        "(e.g. SIH_MASS=1.56 for +30 %%, SIH_IXX=0.0262, SIH_KDV=0.2 for drag)")
    p.add_argument("--change", nargs="+", default=None, metavar="AT[+RAMP]:NAME=VALUE[,...]",
                   help="SIH parameters set during the flight, the controllers not told: seconds after the take-off "
                        "reached its height, e.g. 10:SIH_MASS=1.56 (a payload at 10 s) or 5+20:SIH_T_MAX=7.2 "
                        "(battery sag over 20 s); sent as MAVLink PARAM_SET (docs/px4_sih.md)")
    p.add_argument("--step-hold", type=float, default=6.0, help="seconds each corner of the square is held")
    p.add_argument("--lock", type=Path, default=None, help="flock this file around each build and flight")
    p.add_argument("--keep", type=Path, default=None, help="folder for the runs' working dirs (ULog, console)")
    return p.parse_args(argv)


def px4_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``quadgen px4`` (exit 0 all runs passed, 1 a run failed, 2 bad input)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["firmware"]:
        return _firmware(args[1:])
    a = _parse(args)
    if a.write_params is not None:
        name = next((c for c in (a.controller or []) if c in CONTROLLERS), DEPLOYED)
        try:
            check_output_file(a.write_params)
            vehicle = load_params(a.params).vehicle if a.params is not None else None
            write_text(a.write_params, qgc_params_text(load_controller(name, vehicle), name))
        except (OutputError, ParamsError) as exc:
            print(f"quadgen px4: error: {exc}", file=sys.stderr)
            return 2
        told = f", told the vehicle of {a.params}" if a.params is not None else ""
        print(f"quadgen px4: wrote {a.write_params} (the {name} controller's QG_* parameters{told})")
        return 0
    if a.px4 is None:
        print("quadgen px4: error: no PX4 tree: give --px4 OUT (a px4-tree folder) or set PX4_DIR", file=sys.stderr)
        return 2
    return run_matrix_command(a) if a.matrix is not None else run_benchmark(a)

FIRMWARE_PROG = "quadgen px4 firmware"
#: `make firmware-check`'s report: the instruction counts of the CPU estimate.
DEFAULT_CHECK_REPORT = Path("build") / "firmware" / "report.json"


def _parse_firmware(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=FIRMWARE_PROG, description=(
        "Build complete PX4 v1.14 NuttX firmware with quadgen's module (and the stock image of the same "
        "board beside it) and report flash, RAM and CPU (docs/firmware_px4.md). Exit 0 every board "
        "linked, 1 a build failed, 2 bad input."))
    p.add_argument("--board", nargs="+", default=["px4_fmu-v3_default"], metavar="CONFIG",
                   help=f"PX4 board configs (known: {', '.join(fw.BOARDS)})")
    p.add_argument("--px4", type=Path, default=os.environ.get("PX4_DIR") or None,
                   help="the px4-tree OUT folder (OUT/px4, OUT/env.sh, OUT/venv); default $PX4_DIR")
    p.add_argument("--out", type=Path, default=Path("build") / "firmware_px4",
                   help="where the images, the .params and each board's size report go")
    p.add_argument("--record", type=Path, default=None,
                   help="merge the boards' rows into this record (bench/results/firmware_boards.json)")
    p.add_argument("--check-report", type=Path, default=DEFAULT_CHECK_REPORT,
                   help="`make firmware-check`'s report.json (instructions for the CPU estimate)")
    p.add_argument("--no-stock", action="store_true", help="do not build the stock image for comparison")
    return p.parse_args(list(argv))


def _firmware(argv: Sequence[str]) -> int:
    """``quadgen px4 firmware``: NuttX images for Pixhawk boards (quadgen/px4/firmware_run.py)."""
    a = _parse_firmware(argv)
    try:
        boards = [fw.board(b) for b in a.board]
        if a.px4 is None:
            raise fw.FirmwareError("no PX4 tree: give --px4 OUT (a px4-tree folder) or set PX4_DIR")
        tree = Px4Tree(a.px4)
        if not (PX4_APP / "src" / "CMakeLists.txt").is_file():
            raise fw.FirmwareError(f"the PX4 module source {PX4_APP} is missing (reinstall quadgen, or run from "
                                   "a source checkout)")
        params_text = qgc_params_text(load_controller(DEPLOYED), DEPLOYED)
        if a.record is not None:
            check_output_file(a.record)
    except (TreeError, ParamsError, OutputError) as exc:
        print(f"{FIRMWARE_PROG}: error: {exc}", file=sys.stderr)
        return 2
    check = read_check_report(a.check_report)
    if check is None:
        print(f"{FIRMWARE_PROG}: note: no {a.check_report} (run `make firmware-check`): the CPU estimate is null")
    rows, failed = [], False
    for b in boards:
        say = lambda msg, b=b: print(f"{FIRMWARE_PROG}: {b.config}: {msg}", flush=True)  # noqa: E731
        try:
            row = build_board(tree, b, a.out, check, params_text, a.no_stock, say)
        except (TreeError, OutputError, OSError) as exc:
            print(f"{FIRMWARE_PROG}: {b.config}: FAILED: {exc}", file=sys.stderr)
            failed = True
            continue
        rows.append(row)
        say(f"image {row['image_b']} B; flash {row['flash_used_b']} / {row['flash_total_b']} B (stock "
            f"{row['stock_flash_used_b']}); module text {row['module_text_b']} + data {row['module_data_b']} B "
            f"(actor weights {row['actor_weights_b']}); CPU at 400 Hz {row['cpu_share_400hz_pct']} %")
    if a.record is not None and rows:
        try:
            write_text(a.record, dumps(merge_record(a.record, rows), indent=2) + "\n")
        except OutputError as exc:
            print(f"{FIRMWARE_PROG}: error: {exc}", file=sys.stderr)
            return 2
        print(f"{FIRMWARE_PROG}: wrote {a.record}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(px4_main(sys.argv[1:]))
