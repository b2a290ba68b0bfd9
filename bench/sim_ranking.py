"""Does quadgen's simulator rank the controllers as PX4 SITL + SIH does?  The PX4 comparison's cells
(bench/results/px4_vs_stock.json: the square of steps and the circle, on the nominal vehicle and its
variants) flown in quadgen's simulator by the same controllers, and the order of their position RMSE
compared cell by cell with SIH's (docs/px4_sih.md, "quadgen's simulator against SIH").

The controllers:

- ``stock_like``: a model of stock PX4 v1.14's chain in quadgen's one law: its default position,
  velocity and attitude gains (MPC_XY_P, MPC_XY_VEL_{P,I,D}_ACC, MPC_Z_P, MPC_Z_VEL_{P,I}_ACC,
  MC_ROLL_P, MC_YAW_P) as they are, its rate PID's P and D turned into angular acceleration through the
  vehicle's control allocation (PX4's normalised roll torque 1 is 2 l Tmax for a quad X, yaw torque 1
  is 4 cD_cL Tmax: ControlAllocationPseudoInverse's normalisation), its limits (tilt 45 deg, 12 / 3 /
  1.5 m/s).  Not modelled: the rate loop's integrator and rate limits, PX4's quaternion attitude
  error, its thrust-curve and yaw-weight details;
- ``quadgen_static`` (the deployed cascade), ``quadgen_agent`` (the shipped actor on it, through its
  guard), ``paper`` (the reproduction, nominal cells only).

Two plants: ``ideal`` (the true state, as quadgen trains) and ``sih_estimator``: the errors SIH's EKF2
hands the controller, measured in the matrix's own runs (the median over the nominal runs of each
axis's standard deviation of estimate minus SIH truth: position, velocity, attitude, rates; position
and velocity errors coloured with the median of their correlation times).  Both fly the variant's
motor lag, mass, inertia and drag, the controllers told the nominal vehicle.  SIH's 250 Hz plant
step and its PWM quantisation are not modelled.

Figures as in SIH: the square's position RMSE over each step's settled window (3 s after the switch
to the next), median over the steps; the circle's over the window PX4 flies (first hover, lap, second
hover), of the true position (the controller flies the measured one).  SIH's record has both its
estimate's figure (what PX4's controllers track) and the truth's; the agreement is given against both.
4 seeds per cell, means.  Agreement: over every pair of controllers of a cell, the share whose order is
the same as SIH's (concordant pairs), overall and by pair; the level: the simulator's figure over SIH's.

    .venv/bin/python bench/sim_ranking.py [--seeds 4]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.io.atomic import write_text  # noqa: E402
from quadgen.model import Params, load_params  # noqa: E402
from quadgen.model.params import DEPLOYED, load_controller  # noqa: E402
from quadgen.rl.evaluate import actor_policy  # noqa: E402
from quadgen.robustness.runner import load_candidate  # noqa: E402
from quadgen.sim.conditions.plant_params import scaled_plant  # noqa: E402
from quadgen.sim.conditions.scenario_files import scenario_toml  # noqa: E402
from quadgen.sim.conditions.scenarios import get_scenario  # noqa: E402
from quadgen.sim.engine.backend import load_backend  # noqa: E402
from quadgen.sim.engine.flight import mismatch_backend  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.reference.step_study import SquareSteps  # noqa: E402
from quadgen.sim.scoring.px4_figures import circuit_window, position_figure  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
#: PX4 v1.14.0 defaults (src/modules/mc_pos_control, mc_att_control, mc_rate_control *_params.c).
PX4_DEFAULTS = {"MPC_XY_P": 0.95, "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4, "MPC_XY_VEL_D_ACC": 0.2,
                "MPC_Z_P": 1.0, "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0, "MC_ROLL_P": 6.5, "MC_YAW_P": 2.8,
                "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_D": 0.003, "MC_YAWRATE_P": 0.2}
#: The record's controllers this bench flies, in the order of its table.
CONTROLLERS = ("stock", "quadgen_static", "quadgen_agent", "paper")


def stock_like(model: Params) -> Params:
    """Stock PX4's default chain in quadgen's law, told ``model``'s vehicle (see the module docstring)."""
    v, d = model.vehicle, PX4_DEFAULTS
    roll_torque, yaw_torque = 2.0 * v.l * v.Tmax, 4.0 * v.cD_cL * v.Tmax    # N m per unit of PX4's setpoint
    gains = dataclasses.replace(
        model.gains, kP1_xy=d["MPC_XY_P"], kP2_xy=d["MPC_XY_VEL_P_ACC"], kD_xy=d["MPC_XY_VEL_D_ACC"],
        kI_xy=d["MPC_XY_VEL_I_ACC"], kP1_z=d["MPC_Z_P"], kP2_z=d["MPC_Z_VEL_P_ACC"], kI_z=d["MPC_Z_VEL_I_ACC"],
        kP1_att=d["MC_ROLL_P"], kP1_psi=d["MC_YAW_P"], kP2_att=d["MC_ROLLRATE_P"] * roll_torque / v.Ixx,
        kD_att=d["MC_ROLLRATE_D"] * roll_torque / v.Ixx, kP2_psi=d["MC_YAWRATE_P"] * yaw_torque / v.Izz)
    ctrl = dataclasses.replace(load_params().controller)       # PX4's limits: the defaults' (tilt, speeds)
    return dataclasses.replace(model, gains=gains, controller=ctrl)


def estimator_errors(runs_dir: Path) -> dict[str, list[float]]:
    """Median over the matrix's nominal-vehicle runs of each estimate error statistic (per axis)."""
    stats: dict[str, list[list[float]]] = {}
    for p in runs_dir.glob("*__nominal__*.json"):
        e = (json.loads(p.read_text()).get("flight") or {}).get("estimate_errors")
        for k, v in (e or {}).items():
            stats.setdefault(k, []).append(v)
    return {k: [round(float(x), 4) for x in np.median(np.array(v), axis=0)] for k, v in stats.items()}


#: The shipped scenario of SIH's estimator (quadgen/data/scenarios/sih_estimator.toml), written from the
#: record by ``--write-scenario`` (tests/test_bench_sim_ranking.py checks it is the record's).
SIH_SCENARIO = "sih_estimator"
SCENARIO_FILE = Path(__file__).resolve().parents[1] / "quadgen" / "data" / "scenarios" / f"{SIH_SCENARIO}.toml"


def sih_scenario(errors: dict[str, list[float]]):
    """quadgen's sensor-noise scenario with SIH's estimate errors (one correlation time for position and
    velocity: the median of theirs)."""
    corr = float(np.median(errors["pos_corr_s"] + errors["vel_corr_s"]))
    return dataclasses.replace(
        get_scenario("sensor_noise"), name=SIH_SCENARIO, pos_noise=tuple(errors["pos_m"]),
        vel_noise=tuple(errors["vel_mps"]), att_noise=tuple(errors["att_rad"]), rate_noise=tuple(errors["rate_rps"]),
        estimate_corr_s=corr,
        description="the errors PX4's EKF2 hands the controller in SIH, measured (bench/sim_ranking.py): per-axis "
                    "standard deviations of position, velocity, attitude and rates, position and velocity coloured")


def variant_plant(cell_vehicle: dict[str, float]) -> tuple[float, float, float, float]:
    """(motor lag s, mass factor, inertia factor, drag 1/s) of a record cell's SIH vehicle: its overrides
    of the nominal SIH vehicle, which is quadgen's (SIH_MASS = m, SIH_IXX = Ixx; quadgen.px4.vehicle)."""
    v = load_params().vehicle
    mass = cell_vehicle.get("SIH_MASS", v.m) / v.m
    inertia = cell_vehicle.get("SIH_IXX", v.Ixx) / v.Ixx
    drag = cell_vehicle.get("SIH_KDV", 0.0) / (v.m * mass)      # SIH's drag force per m/s, as acceleration
    return cell_vehicle["SIH_T_TAU"], mass, inertia, drag


def fly_cell(controller: str, mission: str, plant: tuple[float, float, float, float], scenario, seeds: list[int],
             agent) -> float:
    tau, mass, inertia, drag = plant
    model = load_params()
    params = {"stock": stock_like(load_controller(DEPLOYED)), "quadgen_static": load_controller(DEPLOYED),
              "quadgen_agent": load_controller(DEPLOYED), "paper": model}[controller]
    scen = dataclasses.replace(scenario, name=f"{scenario.name}_lag{tau:g}", motor_tau_s=tau,
                               drag=drag > 0 or scenario.drag, drag_xy=drag or scenario.drag_xy,
                               drag_z=drag or scenario.drag_z, gyro=False)
    spec = scaled_plant(params, mass, inertia) if (mass, inertia) != (1.0, 1.0) else None
    if spec is not None:
        scen = spec.scenario(scen)
    backend = mismatch_backend(load_backend("c", params), spec)
    square = SquareSteps()
    if mission == "square":
        flight = make_flight(params, scen, square.trajectory(), len(seeds), backend)
    else:
        flight = make_flight(params, scen, "paper", len(seeds), backend, feedforward=True)
    if controller == "quadgen_agent":
        log = fly(flight, seeds, policy=actor_policy(agent.actor), guard=agent.guard)
    else:
        log = fly(flight, seeds, gains=params.gains.to_vector())
    if log.diverged.any():
        return float("inf")
    if mission == "square":
        return float(np.mean(position_figure(log.t, log.x, log.ref, square=square)))
    return float(np.mean(position_figure(log.t, log.x, log.ref, window=circuit_window(flight.trajectory))))


def agreement(cells: list[dict], plant: str, sih_key: str = "sih_position_rmse_m") -> dict:
    """Concordant pairs of controllers (same order in quadgen's simulator as in SIH's ``sih_key``
    figure), overall and by pair."""
    by_pair: dict[str, list[bool]] = {}
    for c in cells:
        sih, sim = c[sih_key], c[f"{plant}_position_rmse_m"]
        names = [k for k in CONTROLLERS if sih.get(k) is not None and sim.get(k) is not None]
        for a, b in itertools.combinations(names, 2):
            by_pair.setdefault(f"{a} vs {b}", []).append((sih[a] < sih[b]) == (sim[a] < sim[b]))
    every = [v for vs in by_pair.values() for v in vs]
    return {"concordant_share": round(float(np.mean(every)), 3) if every else None, "pairs": len(every),
            "by_pair": {k: {"concordant": int(sum(v)), "of": len(v)} for k, v in by_pair.items()}}


def levels(cells: list[dict], plant: str, sih_key: str) -> dict:
    """The simulator's figure over SIH's, per cell and controller: median and range."""
    r = [c[f"{plant}_position_rmse_m"][k] / c[sih_key][k] for c in cells for k in c[sih_key]
         if c[sih_key][k] and c[f"{plant}_position_rmse_m"].get(k) is not None]
    return {"median_ratio": round(float(np.median(r)), 3), "range": [round(min(r), 3), round(max(r), 3)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--write-scenario", action="store_true",
                    help=f"write quadgen/data/scenarios/{SIH_SCENARIO}.toml from the record's runs first")
    a = ap.parse_args()
    record = json.loads((RESULTS / "px4_vs_stock.json").read_text())
    errors = estimator_errors(RESULTS / "px4_vs_stock_runs")
    if a.write_scenario:
        write_text(SCENARIO_FILE, scenario_toml(sih_scenario(errors)))
        print(f"wrote {SCENARIO_FILE}")
    plants = {"ideal": get_scenario("nominal"), SIH_SCENARIO: get_scenario(SIH_SCENARIO)}
    agent = load_candidate(None, load_params())
    seeds = list(range(300, 300 + a.seeds))
    groups: dict[tuple[str, str], dict[str, dict]] = {}
    for c in record["cells"]:
        if c["mission"] in ("square", "circle") and "changes" not in c["vehicle"] and c["controller"] in CONTROLLERS:
            groups.setdefault((c["mission"], c.get("variant") or "nominal"), {})[c["controller"]] = c
    t0, rows = time.perf_counter(), []
    for (mission, variant), got in groups.items():
        plant = variant_plant(next(iter(got.values()))["vehicle"])
        row = {"mission": mission, "variant": variant, "plant": dict(zip(("motor_tau_s", "mass_x", "inertia_x",
                                                                          "drag_per_s"), plant, strict=True)),
               "sih_position_rmse_m": {k: got[k]["position_rmse_m"] for k in CONTROLLERS if k in got},
               "sih_truth_position_rmse_m": {k: got[k]["position_rmse_truth_m"] for k in CONTROLLERS if k in got}}
        for name, scen in plants.items():
            row[f"{name}_position_rmse_m"] = {k: round(fly_cell(k, mission, plant, scen, seeds, agent), 4)
                                              for k in CONTROLLERS if k in got}
        rows.append(row)
        print(f"{mission:6s} {variant:14s} SIH {row['sih_position_rmse_m']}  ideal {row['ideal_position_rmse_m']}  "
              f"sih_estimator {row['sih_estimator_position_rmse_m']}", flush=True)
    out = {"px4_record": "bench/results/px4_vs_stock.json", "seeds": seeds, "estimate_errors": errors,
           "stock_like_gains": dataclasses.asdict(stock_like(load_controller(DEPLOYED)).gains),
           "cells": rows,
           "agreement": {f"{p} vs SIH {w}": agreement(rows, p, key) for p in plants
                         for w, key in (("estimate", "sih_position_rmse_m"), ("truth", "sih_truth_position_rmse_m"))},
           "level": {f"{p} vs SIH {w}": levels(rows, p, key) for p in plants
                     for w, key in (("estimate", "sih_position_rmse_m"), ("truth", "sih_truth_position_rmse_m"))},
           "timing": {"wall_s": round(time.perf_counter() - t0, 1), "load_average_1_5_15": list(os.getloadavg()),
                      "cpus": os.cpu_count()}}
    for p, ag in out["agreement"].items():
        print(f"{p}: {ag['concordant_share']} of {ag['pairs']} pairs in SIH's order; "
              + "; ".join(f"{k} {v['concordant']}/{v['of']}" for k, v in ag["by_pair"].items()))
    print(f"wrote {write_json('sim_ranking.json', out)}")


if __name__ == "__main__":
    main()
