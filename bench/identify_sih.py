"""`quadgen identify` against PX4 SITL + SIH flights of vehicles whose parameters are known.

SIH (PX4's built-in simulator, src/modules/simulation/simulator_sih) flies a rigid body with
per-motor thrust ``SIH_T_MAX * u_i``, roll and pitch torques ``SIH_L_ROLL/L_PITCH * SIH_T_MAX`` times
the Quad-X differences of the commands ``u_i``, yaw torque ``SIH_Q_MAX`` times theirs, first-order
motor lag ``SIH_T_TAU``, drag force ``-SIH_KDV v`` and angular damping ``-SIH_KDW omega`` (set to 0
here: quadgen's plant has none).  Against quadgen's plant (eq 5, linear thrust map) the truth is:

    hover_ratio          = SIH_MASS g / (4 SIH_T_MAX)             (g = 9.80665, SIH's constant)
    roll_inertia_ratio   = SIH_IXX / (SIH_L_ROLL SIH_T_MAX)       (s^2)
    pitch_inertia_ratio  = SIH_IYY / (SIH_L_PITCH SIH_T_MAX)
    yaw_inertia_ratio    = SIH_IZZ / SIH_Q_MAX
    motor_tau_s          = SIH_T_TAU;   drag_xy = drag_z = SIH_KDV / SIH_MASS

read from the parameters each log records.  Targets: hover ratio within 5 %, motor time constant
within 25 %, inertia ratios within 20 %.

The flights (about 1.5 MB of log per 10 s at SDLOG_PROFILE 25, so not committed) are made with the
PX4 v1.14 SITL harness ``sih-fly`` (Offboard: hover, a 2 m step, a 2 m circle of 8 s, hold, land):

    .venv/bin/python bench/identify_sih.py --fly --sih-fly PATH/sih-fly --px4-tree PX4_TREE --out LOGDIR
    .venv/bin/python bench/identify_sih.py --logs LOGDIR        # fit the logs, write the JSON

``--fly`` runs, for each flight of FLIGHTS, (one PX4 at a time: wrap it in ``flock`` on a shared machine)

    sih-fly PX4_TREE --workdir LOGDIR/NAME --lag TAU --duration D --step 2 --radius 2 --period 8 \\
        --boot-param SDLOG_PROFILE=25 --cmd "param set SIH_MASS ...; ...; sleep 2"

and copies the flight's ULog to LOGDIR/NAME.ulg.  Writes bench/results/identify_sih.json;
``--excerpts tests/data`` also writes the 30 s excerpts the tests fit (tests/test_logs_sih.py).
"""

from __future__ import annotations

import argparse
import gzip
import io
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.logs.identify_report import identify_log  # noqa: E402
from quadgen.logs.reader import open_log  # noqa: E402
from quadgen.logs.segments import Window  # noqa: E402
from quadgen.model import Params, load_params  # noqa: E402
from quadgen.model.params import params_from_dict  # noqa: E402

G_SIH = 9.80665
#: quadgen's vehicle (quadgen/data/default_params.toml) in SIH's terms, and a second, different one.
#: The rate-controller gain scale (MC_*RATE_K) keeps PX4's stock rate loop stable on each.
VEHICLES: dict[str, dict[str, float]] = {
    "quadgen": {"SIH_MASS": 1.2, "SIH_IXX": 0.0131, "SIH_IYY": 0.0131, "SIH_IZZ": 0.0234, "SIH_T_MAX": 8.43,
                "SIH_Q_MAX": 0.0237 * 8.43, "SIH_L_ROLL": 0.225 * math.sqrt(0.5),
                "SIH_L_PITCH": 0.225 * math.sqrt(0.5), "SIH_KDV": 0.3, "SIH_KDW": 0.0,
                "MC_ROLLRATE_K": 0.5, "MC_PITCHRATE_K": 0.5, "MC_YAWRATE_K": 0.5},
    "second": {"SIH_MASS": 2.0, "SIH_IXX": 0.030, "SIH_IYY": 0.040, "SIH_IZZ": 0.060, "SIH_T_MAX": 12.0,
               "SIH_Q_MAX": 0.25, "SIH_L_ROLL": 0.20, "SIH_L_PITCH": 0.18, "SIH_KDV": 0.6, "SIH_KDW": 0.0,
               "MC_ROLLRATE_K": 0.6, "MC_PITCHRATE_K": 0.6, "MC_YAWRATE_K": 0.6},
}
#: (name, vehicle, SIH_T_TAU in s, Offboard seconds)
FLIGHTS: tuple[tuple[str, str, float, float], ...] = (
    ("quadgen_tau30", "quadgen", 0.03, 60.0),
    ("quadgen_tau50", "quadgen", 0.05, 120.0),
    ("second_tau80", "second", 0.08, 120.0),
)
TARGETS = {"hover_ratio": 0.05, "motor_tau_s": 0.25, "roll_inertia_ratio": 0.20, "pitch_inertia_ratio": 0.20,
           "yaw_inertia_ratio": 0.20}


def sih_command(sih_fly: str, tree: str, workdir: Path, vehicle: str, tau: float, duration: float) -> list[str]:
    """The sih-fly command line of one flight."""
    setup = "; ".join(f"param set {k} {v:.6g}" for k, v in VEHICLES[vehicle].items())
    return [sih_fly, tree, "--workdir", str(workdir), "--lag", f"{tau:g}", "--duration", f"{duration:g}",
            "--step", "2", "--radius", "2", "--period", "8", "--boot-param", "SDLOG_PROFILE=25",
            "--cmd", f"{setup}; sleep 2"]


def fly(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, vehicle, tau, duration in FLIGHTS:
        work = out / name
        if work.exists():
            shutil.rmtree(work)
        cmd = sih_command(args.sih_fly, args.px4_tree, work, vehicle, tau, duration)
        print(" ".join(cmd), flush=True)
        subprocess.run(cmd, check=False)  # exit 1 = flown, a position check failed: the log is still good
        logs = sorted((work / "log").rglob("*.ulg"), key=lambda p: p.stat().st_size)
        if not logs:
            raise SystemExit(f"{name}: sih-fly wrote no ULog under {work}")
        shutil.copyfile(logs[-1], out / f"{name}.ulg")


def truth_of(p: dict[str, Any]) -> dict[str, float]:
    """The identifiable quantities of the SIH vehicle from a log's parameters."""
    return {
        "hover_ratio": p["SIH_MASS"] * G_SIH / (4 * p["SIH_T_MAX"]),
        "motor_tau_s": p["SIH_T_TAU"],
        "roll_inertia_ratio": p["SIH_IXX"] / (p["SIH_L_ROLL"] * p["SIH_T_MAX"]),
        "pitch_inertia_ratio": p["SIH_IYY"] / (p["SIH_L_PITCH"] * p["SIH_T_MAX"]),
        "yaw_inertia_ratio": p["SIH_IZZ"] / p["SIH_Q_MAX"],
        "drag_xy": p["SIH_KDV"] / p["SIH_MASS"],
        "drag_z": p["SIH_KDV"] / p["SIH_MASS"],
    }


def base_params(p: dict[str, Any]) -> Params:
    """quadgen parameters with the SIH vehicle's mass, roll arm and yaw ratio (what a user measures)."""
    if math.isclose(p["SIH_MASS"], 1.2, rel_tol=1e-6) and math.isclose(p["SIH_T_MAX"], 8.43, rel_tol=1e-6):
        return load_params()
    return params_from_dict({"vehicle": {"m": p["SIH_MASS"], "l": p["SIH_L_ROLL"] / math.sqrt(0.5),
                                         "cD_cL": p["SIH_Q_MAX"] / p["SIH_T_MAX"]}}, source="SIH vehicle geometry")


def fit_logs(logdir: Path) -> dict[str, Any]:
    rows = []
    for name, vehicle, tau, duration in FLIGHTS:
        path = logdir / f"{name}.ulg"
        if not path.is_file():
            print(f"{name}: {path.name} not found, skipped", flush=True)
            continue
        p = open_log(path, ["vehicle_status"]).params()
        for key, value in {**VEHICLES[vehicle], "SIH_T_TAU": tau}.items():  # the flight FLIGHTS describes
            if not math.isclose(p[key], value, rel_tol=1e-5, abs_tol=1e-9):
                raise SystemExit(f"{name}: the log has {key} = {p[key]}, FLIGHTS says {value}")
        truth = truth_of(p)
        start = time.perf_counter()
        report, _ = identify_log(path, Window(), base_params(p))
        wall = time.perf_counter() - start
        fit = report["fit"]
        errors = {k: (fit[k]["value"] - v) / v for k, v in truth.items()}
        rows.append({
            "flight": name, "vehicle": vehicle, "log": path.name, "offboard_s": duration, "used_s": report["used_s"],
            "sih": {k: p[k] for k in VEHICLES[vehicle]} | {"SIH_T_TAU": p["SIH_T_TAU"]},
            "truth": truth, "fit": {k: fit[k]["value"] for k in fit}, "sigma": {k: fit[k]["sigma"] for k in fit},
            "error_rel": errors,
            "within_target": {k: abs(errors[k]) <= tol for k, tol in TARGETS.items()},
            "r2": report["r2"], "residual_rms": report["residual_rms"], "fit_wall_s": wall,
        })
        line = ", ".join(f"{k} {fit[k]['value']:.4g} (truth {truth[k]:.4g}, {errors[k] * 100:+.1f} %)" for k in TARGETS)
        print(f"{name}: {line}; delay {fit['delay_s']['value'] * 1e3:.1f} ms; fit {wall:.1f} s", flush=True)
    return {"targets_rel": TARGETS, "flights": rows,
            "all_within_target": all(all(r["within_target"].values()) for r in rows) if rows else None,
            "commands": {name: " ".join(sih_command("sih-fly", "PX4_TREE", Path(f"LOGDIR/{name}"), v, tau, d))
                         for name, v, tau, d in FLIGHTS}}


#: The excerpts committed as tests/data/sih_<flight>.ulg.gz (tests/test_logs_sih.py): 30 s of flight.
EXCERPTS: dict[str, tuple[float, float]] = {"quadgen_tau50": (20.0, 50.0), "second_tau80": (20.0, 50.0)}
_EXCERPT_TOPICS = ("actuator_motors", "sensor_combined", "vehicle_attitude", "vehicle_local_position",
                   "vehicle_land_detected", "actuator_armed", "vehicle_status")


def excerpt(src: Path, dst: Path, t0: float, t1: float) -> int:
    """The log at ``src`` cut to the topics identify reads, the high-rate ones to [t0, t1] s (the state
    topics whole), vehicle_local_position to every 5th sample, gzip-compressed to ``dst``; its size."""
    import numpy as np
    from pyulog import ULog

    u = ULog(str(src), list(_EXCERPT_TOPICS))
    for d in u.data_list:
        if d.name in _EXCERPT_TOPICS[:4]:
            t = (d.data["timestamp"].astype(np.int64) - u.start_timestamp) / 1e6
            keep = np.nonzero((t >= t0) & (t <= t1))[0]
            keep = keep[::5] if d.name == "vehicle_local_position" else keep
            d.data = {k: v[keep] for k, v in d.data.items()}
    buf = io.BytesIO()
    u.write_ulog(buf)
    data = gzip.compress(buf.getvalue(), 9, mtime=0)
    dst.write_bytes(data)
    return len(data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--logs", type=Path, help="folder with the flights' logs NAME.ulg")
    parser.add_argument("--fly", action="store_true", help="fly the SIH flights first (needs --sih-fly, --px4-tree)")
    parser.add_argument("--sih-fly", help="path of the sih-fly harness")
    parser.add_argument("--px4-tree", help="the PX4 tree sih-fly flies (its OUT_DIR)")
    parser.add_argument("--out", type=Path, help="folder for the flights' logs (with --fly)")
    parser.add_argument("--excerpts", type=Path, help="also write the test excerpts (EXCERPTS) into this folder")
    args = parser.parse_args()
    if args.fly:
        if not (args.sih_fly and args.px4_tree and args.out):
            parser.error("--fly needs --sih-fly, --px4-tree and --out")
        fly(args)
        args.logs = args.out
    if args.logs is None:
        parser.error("give --logs LOGDIR (or --fly)")
    result = fit_logs(args.logs)
    if not result["flights"]:
        raise SystemExit(f"no flight log found in {args.logs}")
    print(f"all within target: {result['all_within_target']}")
    if args.excerpts is not None:
        for name, (t0, t1) in EXCERPTS.items():
            dst = args.excerpts / f"sih_{name}.ulg.gz"
            print(f"wrote {dst} ({excerpt(args.logs / f'{name}.ulg', dst, t0, t1)} bytes)")
    print(f"wrote {write_json('identify_sih.json', result)}")


if __name__ == "__main__":
    main()
