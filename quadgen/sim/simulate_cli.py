"""`quadgen simulate`: one flight, its metrics, its time series and the paper's figures.

Exit status: 0, 2 for bad input (an input beyond the plausible envelope included, docs/plausibility.md,
unless ``--force``), :data:`quadgen.sim.engine.divergence.EXIT_DIVERGED` (3) when the flight diverged (the
report and ``--out`` are written, the metrics null).  ``--out DIR`` ends with ``DIR/run.json`` (the
command line, scenario, seed, controller, quadgen's version, the files) and removes an earlier run's
files this one does not rewrite (:mod:`quadgen.sim.scoring.run_record`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from quadgen.io import jsonout
from quadgen.io.atomic import write_text
from quadgen.io.inputs import seed
from quadgen.io.outputs import check_output_dir
from quadgen.model.params import load_params
from quadgen.sim.conditions.changes import condition_names, get_condition
from quadgen.sim.conditions.cli_options import (
    add_params_option,
    add_plant_params_option,
    add_scenario_option,
    add_trajectory_option,
)
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.input_envelope import check_flight_inputs
from quadgen.sim.conditions.params_record import params_note, params_summary, params_toml
from quadgen.sim.conditions.plant_params import load_plant_params, plant_toml
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.conditions.user_inputs import flight_trajectory, is_paper_task
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.engine.controller_log import ControllerLog
from quadgen.sim.engine.divergence import EXIT_DIVERGED
from quadgen.sim.engine.flight import mismatch_backend
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.flight_outputs import OUTPUT_NAMES, write_flight_outputs
from quadgen.sim.scoring.metrics import FlightMetrics
from quadgen.sim.scoring.run_record import (
    RUN_JSON,
    command_line,
    controller_name,
    finish_run,
    quadgen_version,
    start_run,
)

__all__ = ["simulate_main"]

UNITS = {"rmse": "rad", "max_err": "rad", "mean_err": "rad", "reward": "eq 26 reward units",
         "reward_sum": "eq 26 reward units", "bin_counts": "agent steps", "n_steps": "agent steps"}
#: Every file ``simulate --out`` may write (an earlier run's that this one does not rewrite are removed).
PLANT_USED = "plant_params_used.toml"
SIMULATE_FILES: tuple[str, ...] = (*OUTPUT_NAMES, "params_used.toml", PLANT_USED, RUN_JSON)


def simulate_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen simulate`; exit 2 with one clear line on bad input, nothing written."""
    parser = argparse.ArgumentParser(
        prog="quadgen simulate",
        description="Fly one task with fixed gains and report it: RMSE and maximum of ||e_eta||, the eq (26) bin "
                    "counts and reward; with --out also timeseries.csv and the error-norm, position and 3-D figures.")
    add_scenario_option(parser)
    add_trajectory_option(parser)
    parser.add_argument("--condition", metavar="NAME|FILE",
                        help="a change during the flight, unknown to the controller: "
                             f"{', '.join(condition_names())} (quadgen/data/conditions) or a condition file; "
                             "its time and size drawn from --seed (docs/adaptation.md)")
    parser.add_argument("--gains", default="manual",
                        help="manual (table 4, default), or a TOML file with a [gains] table")
    add_params_option(parser)
    add_plant_params_option(parser)
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="folder for timeseries.csv (agent rate), the figures and params_used.toml")
    parser.add_argument("--controller-log", action="store_true",
                        help="also write DIR/timeseries_controller.csv at the controller rate (400 Hz by default)")
    parser.add_argument("--seed", type=seed, default=0, help="disturbance seed (default 0)")
    parser.add_argument("--backend", default="c", choices=["c", "numpy", "casadi"],
                        help="simulator backend: c (generated C, default), numpy (generated Python) or casadi "
                             "(the symbolic model itself, slow)")
    parser.add_argument("--feedforward", action="store_true",
                        help="fly the trajectory's velocity and acceleration as feed-forward too, as PX4 streams "
                             "trajectory_setpoint (the paper's controller has none: off by default); "
                        "numerical derivatives, so "
                        "the trajectory should be smooth: a velocity jump is an acceleration spike")
    parser.add_argument("--force", action="store_true",
                        help="fly inputs beyond the plausible envelope (docs/plausibility.md: wind, motor lag, mass "
                             "and inertia ratios, rates, gains outside the optimiser's box), with a note for each")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (with a units map) instead of a table")
    args = parser.parse_args(argv)
    if args.controller_log and args.out is None:
        parser.error("--controller-log needs --out DIR")
    # Validate every input, then the outputs, before anything runs or is written.
    params = load_params(args.params)
    scenario = get_scenario(args.scenario)
    plant = load_plant_params(args.plant_params, params) if args.plant_params is not None else None
    trajectory = flight_trajectory(args.trajectory, params)
    gains = load_gains(args.gains, params)
    condition = get_condition(args.condition) if args.condition is not None else None
    check_flight_inputs(params, scenario, args.scenario, plant, None if str(args.gains) == "manual" else gains,
                        str(args.gains), force=args.force)
    if plant is not None:
        scenario = plant.scenario(scenario)
    if args.out is not None:
        check_output_dir(args.out)
    note = params_note(params)
    if note:
        print(note, file=sys.stderr)
    backend = mismatch_backend(load_backend(args.backend, params), plant)  # plant != model: two calls a step
    ctrl = ControllerLog(backend, params.controller.dt) if args.out is not None else None
    flight = make_flight(params, scenario, trajectory, 1, ctrl if ctrl is not None else backend,
                         feedforward=args.feedforward)
    flight.set_changes(condition)
    log = fly(flight, [args.seed], gains=gains)
    metrics = FlightMetrics.from_errors(log.agent_err[:, 0])
    diverged = log.divergence[0]
    paper = (is_paper_task(args.scenario, args.trajectory, params) and str(args.gains) == "manual"
             and (plant is None or not plant.differs_from(params)) and condition is None and diverged is None)
    result = {**metrics.to_dict(), "reward": metrics.reward_sum, "scenario": args.scenario,
              "trajectory": str(args.trajectory), "gains": str(args.gains), "seed": args.seed, "paper_task": paper,
              "diverged": None if diverged is None else diverged.to_dict(), "params": params_summary(params),
              "units": UNITS}
    if diverged is not None:  # a lost flight has no tracking figures
        result.update(rmse=None, max_err=None, mean_err=None)
    if plant is not None:
        result["plant_params"] = plant.source
    if condition is not None:
        result["condition"] = args.condition
    if args.out is not None:
        start_run(args.out)
        title = (f"scenario {args.scenario}, trajectory {Path(str(args.trajectory)).name}, seed {args.seed}, "
                 f"gains {Path(str(args.gains)).name}" + ("" if diverged is None else f"; {diverged.text()}"))
        files = write_flight_outputs(args.out, log, label=f"{Path(str(args.gains)).name} gains", title=title,
                                     ctrl=ctrl, k_per_agent=params.steps_per_agent,
                                     controller_csv=args.controller_log,
                                     corners=getattr(trajectory, "corner_times", None))
        files.append(write_text(args.out / "params_used.toml", params_toml(params)))
        if plant is not None:
            files.append(write_text(args.out / PLANT_USED, plant_toml(plant)))
        record = {"command": command_line("simulate", argv), "quadgen_version": quadgen_version(),
                  "scenario": args.scenario, "scenario_flown": scenario.to_dict(), "trajectory": str(args.trajectory),
                  "seed": args.seed, "controller": controller_name(params), "gains": str(args.gains),
                  "plant_params": None if plant is None else plant.source, "backend": args.backend,
                  "feedforward": args.feedforward, "force": args.force,
                  **{k: result[k] for k in ("rmse", "max_err", "bin_counts", "reward", "diverged", "units")}}
        files.append(finish_run(args.out, SIMULATE_FILES, files, record))
        result["files"] = [str(p) for p in files]
    if args.json:
        print(jsonout.dumps(result))
    else:
        print(f"quadgen simulate: scenario {args.scenario}, trajectory {args.trajectory}, gains {args.gains}, "
              f"seed {args.seed}")
        if diverged is not None:
            print(f"  flight           {diverged.text()}: no tracking figures (docs/plausibility.md)")
        else:
            print(f"  RMSE ||e_eta||   {metrics.rmse * 1e3:8.3f} e-3 rad" + ("   (paper, manual gains: 12.75 e-3)"
                                                                            if paper else ""))
            print(f"  max ||e_eta||    {metrics.max_err:8.4f} rad")
        print(f"  bin counts       {list(metrics.bin_counts)}" + ("   (paper: [28, 24, 41, 350, 143, 345])"
                                                                 if paper else ""))
        print(f"  reward (eq 26)   {metrics.reward_sum:8.0f}")
        if args.out is not None:
            print(f"  written to {args.out}/: {', '.join(Path(f).name for f in result['files'])}")
    if diverged is not None:
        print(f"quadgen simulate: the flight {diverged.text()}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0


if __name__ == "__main__":
    sys.exit(simulate_main(sys.argv[1:]))
