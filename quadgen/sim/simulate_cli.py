"""`quadgen simulate`: one flight, its metrics, its time series and the paper's figures."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from quadgen.model import layout
from quadgen.sim.runner import FlightLog


def write_flight_outputs(out: Path, log: FlightLog, label: str = "manual") -> list[Path]:
    """The time series CSV and the figures of one single-vehicle flight, each written atomically."""
    from quadgen.analysis import figures
    from quadgen.analysis.metrics import write_timeseries_csv

    out.mkdir(parents=True, exist_ok=True)
    x, ref = log.x[:, 0], log.ref[:, 0]
    cols = {"t": log.t}
    cols.update({name: x[:, i] for i, name in enumerate(layout.STATE)})
    cols.update({name: ref[:, i] for i, name in enumerate(layout.REF)})
    cols["err_norm"] = log.err_norm[:, 0]
    gains = np.vstack([log.gains[:1, 0], log.gains[:, 0]])  # gains held at t; first row = first step's
    cols.update({name: gains[:, i] for i, name in enumerate(layout.TUNED_GAINS)})
    paths = [out / "timeseries.csv", out / "error_norm.png", out / "position.png", out / "path3d.png"]
    write_timeseries_csv(paths[0], cols)
    figures.plot_error_norm(log.t[1:], {label: log.agent_err[:, 0]}, paths[1])
    figures.plot_position_tracking(log.t, x[:, 0:3], ref[:, 0:3], paths[2])
    figures.plot_path_3d(x[:, 0:3], ref[:, 0:3], paths[3])
    return paths


def simulate_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen simulate`; exit 2 with one clear line on bad input, nothing written."""
    from quadgen.analysis.metrics import FlightMetrics
    from quadgen.model.params import load_params
    from quadgen.sim.env import make_flight
    from quadgen.sim.gains_file import load_gains
    from quadgen.sim.runner import fly
    from quadgen.sim.scenarios import get_scenario
    from quadgen.sim.trajectories import get_trajectory

    parser = argparse.ArgumentParser(prog="quadgen simulate", description="Fly one 45 s task and report it.")
    parser.add_argument("--scenario", default="nominal", help="nominal, drag_gyro, wind, sensor_noise, gps_bias, ...")
    parser.add_argument("--trajectory", default="paper", help="paper, helix, or a CSV file (t,x,y,z,yaw)")
    parser.add_argument("--gains", default="manual", help="manual, or a TOML file with a [gains] table")
    parser.add_argument("--params", help="parameter TOML overriding the defaults")
    parser.add_argument("--out", type=Path, help="folder for timeseries.csv and the figures")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--backend", default="c", choices=["c", "numpy", "casadi"])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = parser.parse_args(argv)
    # Validate every input before anything runs or is written.
    params = load_params(args.params)
    scenario = get_scenario(args.scenario)
    trajectory = get_trajectory(args.trajectory, params.trajectory)
    gains = load_gains(args.gains, params)
    flight = make_flight(params, scenario, trajectory, 1, args.backend)
    log = fly(flight, [args.seed], gains=gains)
    metrics = FlightMetrics.from_errors(log.agent_err[:, 0])
    result = {**metrics.to_dict(), "reward": metrics.reward_sum, "scenario": args.scenario,
              "trajectory": str(args.trajectory), "gains": str(args.gains), "seed": args.seed}
    if args.out is not None:
        result["files"] = [str(p) for p in write_flight_outputs(args.out, log, label=f"{args.gains} gains")]
    if args.json:
        print(json.dumps(result))
    else:
        print(f"quadgen simulate: scenario {args.scenario}, trajectory {args.trajectory}, gains {args.gains}")
        print(f"  RMSE ||e_eta||   {metrics.rmse * 1e3:8.3f} e-3 rad   (paper, manual gains: 12.75 e-3)")
        print(f"  max ||e_eta||    {metrics.max_err:8.4f} rad")
        print(f"  bin counts       {list(metrics.bin_counts)}   (paper: [28, 24, 41, 350, 143, 345])")
        print(f"  reward (eq 26)   {metrics.reward_sum:8.0f}")
        if args.out is not None:
            print(f"  figures and time series in {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(simulate_main(sys.argv[1:]))
