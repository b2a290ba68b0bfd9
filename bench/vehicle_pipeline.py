"""Your vehicle, end to end, on SIH vehicles quadgen was never told about: bench/results/vehicle_pipeline.json
(docs/vehicle.md, "Measured on SIH vehicles").

    .venv/bin/python bench/vehicle_pipeline.py --px4 PX4_TREE_OUT [--runs 3] [--vehicles NAME ...]

For each vehicle below (SIH parameters: the truth, used to fly and to score, never given to quadgen):

1. stock PX4 flies the identification flight (``quadgen px4 --mission ident --controller stock``);
2. ``quadgen vehicle fit`` on that log's identification manoeuvres (``--from``/``--to``: the Offboard
   window) with the mass and the arm (what a user weighs and measures);
3. ``quadgen vehicle fit --static --agent --px4``: the same fit kept, the static optimum of every gain of
   the deployed controller for the vehicle (``optimize-gains --all-gains`` at the identified motor lag
   and +2 sigma), the agent trained around it (the robust recipe, its motor lag randomised over the
   identified range), exported and built into SITL;
4. stock PX4 runs its own attitude autotuner on the true vehicle (``--mission autotune``; told the
   identified allocator geometry and hover thrust, as in 5), the gains it writes into a .params file;
5. on the true vehicle (``--sih``), ``--runs`` runs each of the square and the circle: stock PX4 (with
   its default gains, and with the autotuned ones where the tuner converged; its allocator geometry
   and hover thrust from the fit's params.toml), and quadgen as the pipeline leaves it: the static
   optimum (``quadgen_static``) and the agent on it (``quadgen_agent``, ``--generated`` its export);
   beside them the deployed controller's shipped gains told the identified vehicle
   (``quadgen_shipped_gains``, what the module flies with the fit's quadgen.params alone).

Each step's output is kept under bench/results/vehicle_pipeline_runs/<vehicle>/ (the flights' working
folders and ULogs under ``--scratch``) and a step whose output is there is not done again (resumable).
``pipeline_wall_s`` is quadgen's pipeline (the identification flight and every stage of ``quadgen
vehicle fit --static --agent --px4``, each counted once), ``bench_wall_s`` every step with the
comparison flights (None where a kept step's time is not known: :data:`TIMES` keeps each step's time
from when it ran).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from quadgen.cli import main as quadgen_main
from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps
from quadgen.model.params import DEPLOYED
from quadgen.model.vehicle_file import load_vehicle_file
from quadgen.px4 import ulog_metrics as um
from quadgen.px4.cells import cells
from quadgen.px4.matrix_run import sim_start_failure
from quadgen.px4.record import with_ratios

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = RESULTS.parent.parent
RUNS = RESULTS / "vehicle_pipeline_runs"
G_SIH = 9.80665

#: The SIH vehicles: (name, motor lag s, SIH parameters).  X frames (L_ROLL = L_PITCH = arm / sqrt 2).
VEHICLES: list[tuple[str, float, dict[str, float]]] = [
    ("small_0.8kg_20ms", 0.02, {"SIH_MASS": 0.8, "SIH_IXX": 0.005, "SIH_IYY": 0.005, "SIH_IZZ": 0.009,
                                "SIH_T_MAX": 5.0, "SIH_Q_MAX": 0.0237 * 5.0, "SIH_L_ROLL": 0.12,
                                "SIH_L_PITCH": 0.12, "SIH_KDV": 0.0, "SIH_KDW": 0.0}),
    ("heavy_2.5kg_3x_inertia_80ms", 0.08, {"SIH_MASS": 2.5, "SIH_IXX": 0.0393, "SIH_IYY": 0.0393,
                                           "SIH_IZZ": 0.0702, "SIH_T_MAX": 14.0, "SIH_Q_MAX": 0.0237 * 14.0,
                                           "SIH_L_ROLL": 0.2, "SIH_L_PITCH": 0.2, "SIH_KDV": 0.0,
                                           "SIH_KDW": 0.0}),
    ("unequal_inertia_drag_40ms", 0.04, {"SIH_MASS": 1.4, "SIH_IXX": 0.012, "SIH_IYY": 0.02, "SIH_IZZ": 0.03,
                                         "SIH_T_MAX": 9.0, "SIH_Q_MAX": 0.03 * 9.0, "SIH_L_ROLL": 0.16,
                                         "SIH_L_PITCH": 0.16, "SIH_KDV": 0.25, "SIH_KDW": 0.0}),
]
MISSIONS = ("square", "circle")
#: The record's names of the bench's quadgen runs: the pipeline's static optimum (``--controller manual``
#: on its file) is ``quadgen_static`` and the agent trained around it (``agent`` on the same file)
#: ``quadgen_agent``; the deployed controller's shipped gains told the vehicle (``cascade``) are
#: reported beside them as ``quadgen_shipped_gains``.
RECORD_NAMES = {"manual": "quadgen_static", "agent": "quadgen_agent", DEPLOYED: "quadgen_shipped_gains"}
#: The stage of stock's own tuning (PX4's autotune), a comparison.
AUTOTUNE_STAGE = "autotune: stock PX4's mc_autotune_attitude_control in SIH"
#: The bench's steps of quadgen's pipeline proper, from the flight that makes the log to the files that
#: fly the vehicle; ``pipeline_wall_s`` is the flight's time and each stage's of the vehicle folder's
#: pipeline.json (``pipeline_stages``); every step with the comparison flights and stock's autotune is
#: ``bench_wall_s``.
AGENT_STAGE = ("quadgen vehicle fit --static --agent --px4: the static optimum of every gain, the agent trained "
               "around it, exported, built into SITL")
PIPELINE_STAGES = ("identification flight (stock PX4, SIH)", "quadgen vehicle fit", AGENT_STAGE)


def truth(lag: float, sih: dict[str, float]) -> dict[str, float]:
    """What identification should find, in the vehicle file's terms (the yaw inertia as Izz / cD_cL, the
    only combination a log determines without the yaw torque ratio)."""
    return {"Tmax": sih["SIH_T_MAX"], "Ixx": sih["SIH_IXX"], "Iyy": sih["SIH_IYY"],
            "Izz_over_cD_cL": sih["SIH_IZZ"] / (sih["SIH_Q_MAX"] / sih["SIH_T_MAX"]), "motor_tau_s": lag,
            "drag_xy": sih["SIH_KDV"] / sih["SIH_MASS"]}


#: Per vehicle folder: the wall time each step took when it ran ({output file name: s}), so that a
#: resumed bench reports the time of a step it keeps.
TIMES = "stage_times.json"


def step(work: Path, out: Path, argv: list[str], command: str, stages: list[dict[str, Any]], name: str) -> int:
    """Run ``quadgen COMMAND ARGV`` unless its output ``out`` (in the vehicle's folder ``work``) is there;
    its wall time into ``stages`` (a kept step's from when it ran, :data:`TIMES`; None if not known)."""
    times_file = work / TIMES
    times = json.loads(times_file.read_text()) if times_file.exists() else {}
    key = out.relative_to(work).as_posix()
    if out.exists():
        stages.append({"name": name, "wall_s": times.get(key), "kept": True})
        return 0
    t0 = time.monotonic()
    code = quadgen_main([command, *argv])
    wall = round(time.monotonic() - t0, 1)
    if out.suffix == ".json" and out.exists():       # the committed record names no path of this machine
        out.write_text(out.read_text().replace(f"{ROOT}/", ""))
    stages.append({"name": name, "wall_s": wall})
    if out.exists():
        write_text(times_file, dumps(times | {key: wall}, indent=2) + "\n")
    return code


def one_vehicle(px4: str, name: str, lag: float, sih: dict[str, float], runs: int, instance: int,
                scratch: Path) -> dict[str, Any]:
    work = RUNS / name                     # the results (JSON, the vehicle folder); ULogs under scratch
    work.mkdir(parents=True, exist_ok=True)
    logs = scratch / name
    logs.mkdir(parents=True, exist_ok=True)
    sih_args = [f"{k}={v:g}" for k, v in sih.items()]
    # the module is built (incrementally: seconds) for every call, from the C it is to fly
    common = ["--px4", px4, "--lag", f"{lag:g}", "--sih", *sih_args, "--speed", "4", "--instance", str(instance)]
    stages: list[dict[str, Any]] = []
    ident = work / "ident.json"
    code = step(work, ident, [*common, "--controller", "stock", "--mission", "ident", "--keep", str(logs), "--out",
                        str(ident)], "px4", stages, "identification flight (stock PX4, SIH)")
    if code == 2:
        raise SystemExit(2)
    rec = json.loads(ident.read_text())["runs"][0]
    found = list((logs / rec["workdir"]).rglob(rec["ulog"] or "-"))
    if not found:
        raise SystemExit(f"{name}: the identification flight's ULog is gone from {logs}: delete {ident} to fly "
                         "it again")
    ulog = found[0]
    arm = sih["SIH_L_ROLL"] * math.sqrt(2.0)
    # The identification manoeuvres (the Offboard window), in seconds of the log: what a user gives
    # with --from/--to (the take-off and the landing, in ground contact, are no part of the fit).
    window = rec["mission"]["phases"]["offboard"]
    t0 = um.load(ulog).t0_us / 1e6
    fit_dir = work / "vehicle"
    fit_args = ["fit", str(ulog), "--mass", f"{sih['SIH_MASS']:g}", "--arm", f"{arm:g}", "--name", name, "--from",
                f"{window['t_start'] - t0:.2f}", "--to", f"{window['t_end'] - t0:.2f}", "--out", str(fit_dir)]
    fit_code = step(work, fit_dir / "pipeline.json", fit_args, "vehicle", stages, "quadgen vehicle fit")
    if fit_code == 2:
        raise SystemExit(f"{name}: quadgen vehicle fit refused the flight (see above)")
    # the same command with the static optimum, the agent and the module stages: the kept stages stay,
    # every gain is searched for this vehicle, the agent trained around that, exported and built into SITL
    agent_code = step(work, fit_dir / "export" / "quadgen_actor.c", [*fit_args, "--static", "--agent", "--px4", px4],
                      "vehicle", stages, AGENT_STAGE)
    if agent_code == 2:
        raise SystemExit(f"{name}: quadgen vehicle fit --static --agent failed (see above)")
    for f in ("identify.json", "params.toml"):     # the committed results name no path of this machine
        p = fit_dir / f
        p.write_text(p.read_text().replace(str(scratch), "<scratch>"))
    unc = json.loads((fit_dir / "vehicle_uncertainty.json").read_text())
    vf = load_vehicle_file(fit_dir / "vehicle.toml")
    got = {"Tmax": vf.vehicle.Tmax, "Ixx": vf.vehicle.Ixx, "Iyy": vf.vehicle.Iyy,
           "Izz_over_cD_cL": vf.vehicle.Izz / vf.vehicle.cD_cL, "motor_tau_s": vf.vehicle.motor_tau_s,
           "drag_xy": vf.drag_xy}
    true = truth(lag, sih)
    err = {k: round(100.0 * (got[k] - true[k]) / true[k], 1) if true[k] else None for k in true}
    # stock's own tuning of the same vehicle: PX4's autotune in SIH, stock told the identified
    # allocation and hover thrust as in the flights below (not part of quadgen's pipeline)
    tune = work / "autotune.json"
    tuned = work / "autotune.params"
    params_arg = ["--params", str(fit_dir / "params.toml"), "--keep", str(logs)]
    step(work, tune, [*common, "--controller", "stock", "--mission", "autotune", *params_arg, "--out", str(tune),
                      "--autotune-out", str(tuned)], "px4", stages, AUTOTUNE_STAGE)
    autotune = json.loads(tune.read_text()).get("autotune") or {}
    all_runs: list[dict[str, Any]] = []
    for mission in MISSIONS:
        res = work / f"{mission}.json"
        step(work, res, [*common, "--controller", "stock", "cascade", "--mission", mission, "--repeat", str(runs),
                         *params_arg, "--out", str(res)], "px4", stages,
             f"{mission}: stock and quadgen told the identified vehicle, {runs} runs each")
        flown = json.loads(res.read_text())["runs"]
        if tuned.exists():
            res_at = work / f"{mission}_autotune.json"
            step(work, res_at, [*common, "--controller", "stock_autotune", "--autotuned", str(tuned), "--mission",
                                mission, "--repeat", str(runs), *params_arg, "--out", str(res_at)], "px4", stages,
                 f"{mission}: stock with PX4's autotuned gains, {runs} runs")
            flown += json.loads(res_at.read_text())["runs"]
        # the vehicle folder says what it deploys (pipeline.json "deploy"): the static optimum's parameters
        deployed = json.loads((fit_dir / "pipeline.json").read_text())["deploy"]
        optimum = ["--params", str(fit_dir / deployed["params"]), "--keep", str(logs)]
        res_st = work / f"{mission}_static.json"
        step(work, res_st, [*common, "--gains", "manual", "--mission", mission, "--repeat", str(runs), *optimum,
                            "--out", str(res_st)], "px4", stages,
             f"{mission}: quadgen with the static optimum found for the vehicle, {runs} runs")
        flown += json.loads(res_st.read_text())["runs"]
        res_ag = work / f"{mission}_agent.json"
        step(work, res_ag, [*common, "--controller", "agent", "--generated", str(fit_dir / "export"),
                            "--mission", mission, "--repeat", str(runs), *optimum, "--out", str(res_ag)], "px4",
             stages, f"{mission}: quadgen with the agent trained for the vehicle around it, {runs} runs")
        flown += json.loads(res_ag.read_text())["runs"]
        for r in flown:
            r["gains"] = RECORD_NAMES.get(r["gains"], r["gains"])
            why = sim_start_failure(r)        # lost to the harness (a starved stream), not flown: not counted
            all_runs.append(r | {"mission_name": mission} | ({"discarded": why} if why else {}))
    # quadgen's pipeline, stage by stage as the vehicle folder's pipeline.json keeps each one's time
    # (a stage kept by a later call counted once, from when it ran), after the flight that made the log
    fit_stages = [{"name": f"quadgen vehicle fit: {k}", "wall_s": v["wall_s"]}
                  for k, v in json.loads((fit_dir / "pipeline.json").read_text())["stages"].items()]
    ours = [s["wall_s"] for s in stages if s["name"] == PIPELINE_STAGES[0]] + [s["wall_s"] for s in fit_stages]
    every = ours + [s["wall_s"] for s in stages if s["name"] not in PIPELINE_STAGES]   # and the comparison
    return {"name": name, "sih": {**sih, "SIH_T_TAU": lag}, "identified": unc, "identified_error_pct": err,
               "margins_met": fit_code == 0, "stages": stages, "pipeline_stages": [stages[0], *fit_stages],
               "pipeline_wall_s": None if None in ours else round(sum(ours), 1),
               "bench_wall_s": None if None in every else round(sum(every), 1),
               "autotune": {k: autotune.get(k) for k in ("converged_runs", "gains", "summary")}
               | {"runs": [{k: r.get(k) for k in ("outcome", "last_stage", "tune_s")}
                           for r in autotune.get("runs", [])]},
               "discarded_runs": [{"mission": r["mission_name"], "controller": r["gains"], "why": r["discarded"]}
                                  for r in all_runs if r.get("discarded")],
               "cells": with_ratios(cells({"runs": all_runs}))}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench/vehicle_pipeline.py", description=__doc__.splitlines()[0])
    ap.add_argument("--px4", required=True, help="the px4-tree OUT folder")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--vehicles", nargs="+", default=[v[0] for v in VEHICLES], choices=[v[0] for v in VEHICLES])
    ap.add_argument("--out", type=Path, default=RESULTS / "vehicle_pipeline.json")
    ap.add_argument("--instance", type=int, default=0, help="PX4 instance (another one may fly beside it)")
    ap.add_argument("--scratch", type=Path, default=Path(tempfile.gettempdir()) / "quadgen_vehicle_pipeline",
                    help="where the runs' working folders and ULogs go (not the results)")
    a = ap.parse_args(argv)
    out: dict[str, Any] = {"vehicles": []}
    for name, lag, sih in VEHICLES:
        if name not in a.vehicles:
            continue
        v = one_vehicle(a.px4, name, lag, sih, a.runs, a.instance, a.scratch)
        out["vehicles"].append(v)
        write_text(a.out, dumps(out, indent=2) + "\n")
        for c in v["cells"]:
            print(f"{name} {c['mission']:7s} {c['controller']:14s} runs {c['runs']} lost {c['lost_control_runs']} "
                  f"pos {c['position_rmse_m']} m" + (f" x{c['position_rmse_vs_stock']}" if "position_rmse_vs_stock"
                                                     in c else ""))
        print(f"{name}: identified error % {v['identified_error_pct']}")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
