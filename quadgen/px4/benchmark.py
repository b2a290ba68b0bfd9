"""The PX4 SITL + SIH benchmark: quadgen's PX4 module and stock PX4 fly a scripted mission side by side
(``quadgen px4``; docs/px4_sih.md).

For quadgen's runs the module (px4_app/) is built into SITL in its own build folder
(OUT/px4/build/sitl_qg by default); stock runs use the tree's build/px4_sitl_default as it is.  Each
run boots SIH (airframe 10040) with the vehicle set to quadgen's parameters and the IMU at the
controller rate, hands control to quadgen_rl with px4_app/init/extras.txt (not for stock), and flies:
``commander takeoff``, the Offboard part (the paper's circle with feed-forward, or the 6 m square of
position steps), Hold, an Offboard link loss (PX4's failsafe) and Land.  For the circle the same
trajectory and vehicle through ``quadgen sitl`` are flown alongside.  The JSON is rewritten after
every run (atomically).

Exit status: 0 every run passed its checks, 1 a run failed (see the JSON), 2 bad input or no PX4.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import signal
import sys
import tempfile
from pathlib import Path
from typing import Any

from quadgen.io.atomic import OutputError, write_text
from quadgen.io.jsonout import dumps
from quadgen.io.outputs import check_output_file
from quadgen.model.params import CONTROLLERS, ParamsError, load_controller, load_params
from quadgen.px4 import run as px4run
from quadgen.px4.autotune import AutotuneError, autotune_result, read_autotuned
from quadgen.px4.cells import CONTROLLER_CHOICES, STOCK_AUTOTUNE, STOCK_CONTROLLERS, agent_base, cells
from quadgen.px4.changes import ChangeError, parse_change
from quadgen.px4.lock import exclusive
from quadgen.px4.matrix import MatrixError, load_matrix
from quadgen.px4.matrix_run import run_matrix, runs_folder
from quadgen.px4.missions import MissionPlan, MissionPlanError, get_mission
from quadgen.px4.reference import ReferenceError, StepWindow
from quadgen.px4.sitl_compare import sitl_run
from quadgen.px4.tree import (
    MODULE_BUILD,
    PX4_APP,
    Px4Tree,
    TreeError,
    built_from,
    generated_args,
    module_cmake_args,
)
from quadgen.px4.vehicle import SIH_T_TAU_MIN, VehicleError, sih_vehicle
from quadgen.sim.reference.trajectory_base import TrajectoryError

SITL_AGREEMENT = 0.25     # the benchmark's target: SIH within 25 % of quadgen sitl


class UsageError(ValueError):
    """Bad command-line input (one line, exit 2)."""


def parse_sih_overrides(items: list[str], known: dict[str, float]) -> dict[str, float]:
    """``NAME=VALUE`` pairs of SIH parameters that make the flown vehicle differ from the one the
    controllers are told (mass, inertia, drag): every NAME one of :func:`sih_vehicle`'s (SIH_T_TAU
    is ``--lag``), every VALUE finite, and the physical ones positive."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().upper()
        if not sep or name not in known or name == "SIH_T_TAU":
            valid = ", ".join(k for k in known if k != "SIH_T_TAU")
            raise UsageError(f"--sih {item!r}: give NAME=VALUE with NAME one of {valid} (the motor lag is --lag)")
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"--sih {item!r}: {text!r} is not a number") from None
        signed, drag = name in ("SIH_IXY", "SIH_IXZ", "SIH_IYZ"), name in ("SIH_KDV", "SIH_KDW")
        if not math.isfinite(value) or (drag and value < 0) or not (signed or drag or value > 0):
            what = "finite" if signed else "finite and not negative" if drag else "finite and positive"
            raise UsageError(f"--sih {item!r}: must be {what}")
        out[name] = value
    return out


def write_json(path: Path, data: Any) -> None:
    """Strict JSON, written atomically (the previous file stays whole if anything fails)."""
    write_text(path, dumps(data, indent=2) + "\n")


def window_record(plan: MissionPlan, window: Any, params: Any) -> dict[str, Any] | None:
    """What the record says of a mission's Offboard window (None: the mission has none)."""
    if window is None:
        return None
    if plan.window == "circle":
        return {"source": "quadgen.sim.reference.trajectories paper", "radius_m": params.trajectory.radius_m,
                "altitude_m": params.trajectory.altitude_m, "offboard_window_s": [window.t_start, window.t_end],
                "circle_s": params.trajectory.circle_s}
    if isinstance(window, StepWindow):
        return {"source": plan.window, "corners_ned_m": [list(c) for c in window.corners],
                "hold_s": window.hold_s, "settle_s": window.settle_s}
    return {"source": plan.window, **dataclasses.asdict(window)}


def run_headline(rec: dict[str, Any]) -> dict[str, Any]:
    """The run's record with the benchmark's headline fields first."""
    keys = ("gains", "motor_lag_s", "takeoff", "airborne_s", "max_position_error_m", "att_err_rmse_rad",
            "max_tilt_deg", "saturated_share", "failsafes", "lost_control", "disarmed_in_air",
            "landed_and_disarmed", "rate_hz", "passed")
    return {**{k: rec.get(k) for k in keys}, **{k: v for k, v in rec.items() if k not in keys}}


def build_module(tree: Px4Tree, build_dir: Path, a: Any, say: Any) -> tuple[bool, dict[str, Any], int | None]:
    """Build the module into ``build_dir`` (or with ``a.no_build`` take it as it is): (ok, the build's
    record, its warnings)."""
    if a.no_build:
        ok = (build_dir / "bin" / "px4").is_file()
        want = built_from(generated_args(getattr(a, "generated", None)) or module_cmake_args())
        have = built_from(tuple(tree.config_stamp(build_dir)))
        if ok and have is not None and have != want:
            raise TreeError(f"the module build {build_dir.name} was compiled from {have}, not {want}: drop --no-build "
                            "(or give the --generated it was built with)")
        return ok, {"ok": ok, "skipped": "--no-build", "module_c": have}, None
    with exclusive(a.lock, say):
        b = tree.build(build_dir, PX4_APP, say, cmake_args=generated_args(getattr(a, "generated", None)))
    say(f"module build: {'ok' if b.ok else 'FAILED'}, {len(b.warnings)} warnings ({b.seconds:.0f} s)")
    for line in b.errors[:10]:
        say(f"  {line}")
    return b.ok, b.to_json(), len(b.warnings)


def run_matrix_command(a: Any) -> int:
    """``quadgen px4 --matrix [FILE]``: check everything, build the module once, fly the matrix."""
    say = lambda s: print(f"quadgen px4: {s}", flush=True)  # noqa: E731
    try:
        if a.speed is not None and not a.speed > 0:
            raise UsageError(f"--speed {a.speed:g} must be positive")
        if importlib.util.find_spec("pymavlink") is None:
            raise UsageError("pymavlink is not installed: the mission talks MAVLink to PX4 "
                             "(pip install 'quadgen[px4]')")
        params = load_params(a.params)
        matrix = load_matrix(Path(a.matrix), sih_vehicle(params, 0.05), CONTROLLER_CHOICES)
        tree = Px4Tree(a.px4)
        out = a.out or Path("px4_vs_stock.json")
        check_output_file(out)
        if a.keep is not None and not a.keep.is_dir():
            raise UsageError(f"--keep {a.keep}: not a folder")
        if any(c.controller == "stock" for c in matrix.cells):
            tree.px4_binary(tree.stock_build)
    except (UsageError, TreeError, ParamsError, VehicleError, OutputError, MatrixError) as exc:
        print(f"quadgen px4: error: {exc}", file=sys.stderr)
        return 2
    for s in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, _raise_interrupt)
    try:
        build_dir = (a.build_dir or tree.src / "build" / MODULE_BUILD).resolve()
        quadgen = any(c.controller != "stock" for c in matrix.cells)
        module_ok = quadgen and build_module(tree, build_dir, a, say)[0]
        version = tree.version(build_dir if module_ok else tree.stock_build)
        startup = px4run.module_startup(PX4_APP / "init" / "extras.txt")
        return run_matrix(matrix, tree, build_dir, module_ok, startup, params, out, a, version)
    except KeyboardInterrupt:
        print(f"quadgen px4: interrupted; the runs flown are kept in {runs_folder(out)}, the record in {out}; "
              "the same command resumes", file=sys.stderr)
        return 2
    except TreeError as exc:
        print(f"quadgen px4: error: {exc}", file=sys.stderr)
        return 2


def _raise_interrupt(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def run_benchmark(a: Any) -> int:
    """Fly the benchmark the parsed command line ``a`` (quadgen.px4.px4_cli) describes; the exit status."""
    say = lambda s: print(f"quadgen px4: {s}", flush=True)  # noqa: E731
    try:
        for lag in a.lag:
            if not lag >= SIH_T_TAU_MIN:
                raise UsageError(f"--lag {lag:g}: SIH's motor model needs a time constant >= {SIH_T_TAU_MIN} s")
        if a.gains == "none" and not a.stock and not a.controller:
            raise UsageError("nothing to fly: --gains none without --stock")
        if a.repeat < 1:
            raise UsageError(f"--repeat {a.repeat}: at least 1")
        a.speed = 1.0 if a.speed is None else a.speed
        if not a.speed > 0:
            raise UsageError(f"--speed {a.speed:g} must be positive")
        if importlib.util.find_spec("pymavlink") is None:
            raise UsageError("pymavlink is not installed: the mission talks MAVLink to PX4 "
                             "(pip install 'quadgen[px4]')")
        params = load_params(a.params)
        if a.radius is not None:
            if not a.radius > 0:
                raise UsageError(f"--radius {a.radius:g} must be positive")
            params = dataclasses.replace(params, trajectory=dataclasses.replace(params.trajectory, radius_m=a.radius))
        plan = get_mission(a.mission)
        if plan.window == "square" and not a.step_hold > 3.0:
            raise UsageError(f"--step-hold {a.step_hold:g}: more than the 3 s before a step's settled window")
        window = plan.offboard_window(params, a.step_hold)
        if plan.window != "circle":
            a.no_sitl = True             # quadgen sitl flies the paper's task only
        if plan.feedforward != "full":
            a.feedforward = plan.feedforward
        known = sih_vehicle(params, a.lag[0])
        sih = parse_sih_overrides(a.sih or [], known)
        changes = tuple(parse_change(c) for c in a.change or [])
        a.out = a.out or Path("px4_sih.json")
        autotuned = {}
        if STOCK_AUTOTUNE in (a.controller or []):
            if a.autotuned is None:
                raise UsageError(f"--controller {STOCK_AUTOTUNE} flies the gains of --autotuned FILE (what "
                                 "--mission autotune writes)")
            autotuned = read_autotuned(a.autotuned)
        if a.autotune_out is not None and plan.name != "autotune":
            raise UsageError("--autotune-out is for --mission autotune")
        if plan.name == "autotune":
            a.autotune_out = a.autotune_out or a.out.with_suffix(".params")
            check_output_file(a.autotune_out)
        tree = Px4Tree(a.px4)
        generated_args(a.generated)          # an exported set that is not one: one line, before any flight
        check_output_file(a.out)
        if a.keep is not None and not a.keep.is_dir():
            raise UsageError(f"--keep {a.keep}: not a folder")
        if a.stock or set(a.controller or []) & set(STOCK_CONTROLLERS):
            tree.px4_binary(tree.stock_build)
    except (UsageError, TreeError, ParamsError, TrajectoryError, ReferenceError, VehicleError, OutputError,
            MissionPlanError, ChangeError, AutotuneError) as exc:
        print(f"quadgen px4: error: {exc}", file=sys.stderr)
        return 2

    for s in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, _raise_interrupt)

    gains = {"both": ["manual", "agent"], "none": []}.get(a.gains, [a.gains])
    if a.controller:
        gains = [c for c in a.controller if c not in STOCK_CONTROLLERS]
        a.stock = "stock" in a.controller
    # named controllers fly their gains told the vehicle of --params (the defaults' without it)
    spec_params = {g: load_controller(agent_base(g) or g, params.vehicle) for g in gains
                   if g in CONTROLLERS or agent_base(g) is not None}
    cfg = plan.mission_config(params, a.hold, a.speed, a.instance, a.feedforward)
    workroot = a.keep.resolve() if a.keep else Path(tempfile.mkdtemp(prefix="px4_sih-"))
    say(f"runs' working dirs in {workroot}")
    result: dict[str, Any] = {
        "px4": None, "warnings": None,
        "vehicle": sih_vehicle(params, a.lag[0]) | sih | {"SIH_T_TAU": a.lag}, "sih_overrides": sih,
        "changes": [c.label for c in changes],
        "trajectory": window_record(plan, window, params),
        "mission": dataclasses.asdict(cfg) | {"name": plan.name, "phases": list(plan.phases),
                                              "description": plan.description, "px4_params": plan.px4_params,
                                              "offboard_loss_action": "Hold (COM_OBL_RC_ACT 5)"},
        "module_c": str(a.generated) if a.generated is not None else "generated/c",
        "runs": [], "sitl": [], "comparison": [],
    }
    # The sitl side flies the same setpoints: velocity and acceleration feed-forward unless position only.
    sitl_ff = a.feedforward != "none"
    if a.sitl_only:
        result = json.loads(a.out.read_text())
        result["sitl"] = [sitl_run(params, g, lag, window, sitl_ff) for g in gains for lag in a.lag]
        result["comparison"] = compare(result)
        write_json(a.out, result)
        print_table(result)
        return 0
    try:
        if a.stock:
            result["px4"] = tree.version(tree.stock_build)
        if not a.no_sitl:
            for g in (g for g in gains if g not in spec_params):
                for lag in a.lag:
                    r = sitl_run(params, g, lag, window, sitl_ff)
                    result["sitl"].append(r)
                    say(f"quadgen sitl {g} lag {lag:g} s: circle RMSE ||e_eta|| {r['att_err_rmse_rad']:.4g} rad")
        build_dir = (a.build_dir or tree.src / "build" / MODULE_BUILD).resolve()
        module_ok = False
        if gains:
            module_ok, result["build"], result["warnings"] = build_module(tree, build_dir, a, say)
            if module_ok:
                result["px4"] = result["px4"] or tree.version(build_dir)
        write_json(a.out, result)
        specs = [px4run.RunSpec("stock", lag, tree.stock_build, [], [], sih=sih, changes=changes)
                 for lag in a.lag] if a.stock else []
        specs += [px4run.RunSpec(STOCK_AUTOTUNE, lag, tree.stock_build, [], [], sih=sih, changes=changes,
                                 px4_params=autotuned) for lag in a.lag] if autotuned else []
        startup = px4run.module_startup(PX4_APP / "init" / "extras.txt") if gains else []
        specs += [px4run.RunSpec(g, lag, build_dir, startup, ["quadgen_rl status"], spec_params.get(g), sih, changes)
                  for g in gains for lag in a.lag]
        specs = [spec for spec in specs for _ in range(a.repeat)]
        for spec in specs:
            if spec.gains not in STOCK_CONTROLLERS and not module_ok:
                result["runs"].append({"gains": spec.gains, "motor_lag_s": spec.motor_lag_s, "passed": False,
                                       "skipped": "the module did not build"})
                continue
            say(f"run {spec.name}")
            with exclusive(a.lock, say):
                rec, ulog = px4run.fly_run(spec, params, window, cfg, workroot, say, plan)
            result["runs"].append(run_headline(rec))
            if ulog is not None:
                say(f"  ULog {ulog}")
            say(f"  {spec.name}: {'passed' if rec['passed'] else 'FAILED'} "
                f"{[k for k, v in rec.get('checks', {}).items() if not v]}")
            write_json(a.out, result)
        result["comparison"] = compare(result)
        result["cells"] = cells(result, a.mission)
        if plan.name == "autotune":
            result["autotune"] = autotune_result(result["runs"], a.autotune_out, sih)
            say(result["autotune"]["summary"])
        write_json(a.out, result)
    except KeyboardInterrupt as exc:
        write_json(a.out, result | {"interrupted": str(exc) or "interrupted"})
        print(f"quadgen px4: interrupted; partial results in {a.out}", file=sys.stderr)
        return 2
    except TreeError as exc:
        write_json(a.out, result | {"error": str(exc)})
        print(f"quadgen px4: error: {exc}", file=sys.stderr)
        return 2
    print_table(result)
    say(f"wrote {a.out}")
    return 0 if result["runs"] and all(r.get("passed") for r in result["runs"]) else 1


def compare(result: dict[str, Any]) -> list[dict[str, Any]]:
    """SIH vs quadgen sitl, circle RMSE of ||e_eta|| (whole window and its parts) for each quadgen run that
    flew the circle, with the estimate errors SIH gave the controller (sitl measures exactly)."""
    sitl = {(s["gains"], s["motor_lag_s"]): s for s in result["sitl"]}
    out = []
    for r in result["runs"]:
        s = sitl.get((r["gains"], r["motor_lag_s"]))
        if s is None or r.get("att_err_rmse_rad") is None:
            continue
        row = {"gains": r["gains"], "motor_lag_s": r["motor_lag_s"], "sih_att_err_rmse_rad": r["att_err_rmse_rad"],
               "sitl_att_err_rmse_rad": round(s["att_err_rmse_rad"], 5),
               "sih_over_sitl": round(r["att_err_rmse_rad"] / s["att_err_rmse_rad"], 3),
               "sih_parts_rad": r["offboard"]["att_err_rmse_parts_rad"],
               "sitl_parts_rad": {k: round(v, 5) for k, v in s["att_err_rmse_parts_rad"].items()}}
        row["feedforward"] = r.get("mission", {}).get("phases", {}).get("offboard", {}).get("feedforward")
        row["sih_estimate_errors"] = r.get("flight", {}).get("estimate_errors")
        row["within_25pct"] = abs(row["sih_over_sitl"] - 1.0) <= SITL_AGREEMENT
        out.append(row)
    return out


def print_table(result: dict[str, Any]) -> None:
    print(f"PX4 {result['px4']}, module warnings {result['warnings']}")
    print(f"{'gains':7s} {'lag s':>6s} {'takeoff':>7s} {'air s':>6s} {'pos m':>6s} {'att rad':>8s} {'tilt':>5s} "
          f"{'sat':>5s} {'Hz':>5s} {'lost':>5s} {'dis.air':>7s} {'landed':>6s} passed")
    for r in result["runs"]:
        if "skipped" in r:
            print(f"{r['gains']:7s} {r['motor_lag_s']:6g}  skipped: {r['skipped']}")
            continue

        def f(v: Any, fmt: str) -> str:
            return format(v, fmt) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)
        print(f"{r['gains']:7s} {r['motor_lag_s']:6g} {f(r['takeoff'], '>7')} {f(r['airborne_s'], '6.1f')} "
              f"{f(r['max_position_error_m'], '6.2f')} {f(r['att_err_rmse_rad'], '8.4f')} "
              f"{f(r['max_tilt_deg'], '5.1f')} "
              f"{f(r['saturated_share'], '5.3f')} {f(r['rate_hz'], '5.0f')} {f(r['lost_control'], '>5')} "
              f"{f(r['disarmed_in_air'], '>7')} {f(r['landed_and_disarmed'], '>6')} {r['passed']}")
        st = r.get("steps")
        if st and st.get("steps"):
            print(f"{'':15s}steps: time to 0.3 m {[s['time_to_0p3m_s'] for s in st['steps']]} s, settled RMSE "
                  f"{st['median_settled_rmse_m']} m (truth {st['median_settled_rmse_truth_m']} m) median")
    for c in result["comparison"]:
        sp, tp = c["sih_parts_rad"], c["sitl_parts_rad"]
        print(f"SIH vs quadgen sitl, {c['gains']} lag {c['motor_lag_s']:g} s, feed-forward {c['feedforward']}: "
              f"{c['sih_att_err_rmse_rad']:.4g} vs {c['sitl_att_err_rmse_rad']:.4g} rad (x{c['sih_over_sitl']:.2f}); "
              + ", ".join(f"{k} {sp[k]:.4g} vs {tp[k]:.4g}" for k in ("hover", "lap", "lap_settled") if sp.get(k)))

