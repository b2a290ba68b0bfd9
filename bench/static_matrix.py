"""The best single static gain set for the whole robustness matrix (CMA-ES, training seeds).

quadgen.robustness.static_opt on the full matrix's conditions, trajectories and mismatches, flown on
the training seeds 1000 and 1001 (the matrix evaluates on 4e9 + i).  Writes the gains to
quadgen/data/static_matrix.toml (the matrix's ``--static`` opponent of the robust agent) and the search
to bench/results/static_matrix.json.

    .venv/bin/python bench/static_matrix.py [--seeds 2] [--popsize 8] [--max-iter 15] [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _results import write_json  # noqa: E402

from quadgen.model import layout, load_params  # noqa: E402
from quadgen.robustness.matrix import FULL, QUICK  # noqa: E402
from quadgen.robustness.static_opt import TRAINING_SEED_BASE, optimize_matrix_static  # noqa: E402
from quadgen.sim.conditions.gains_file import save_gains  # noqa: E402

GAINS_FILE = Path(__file__).resolve().parents[1] / "quadgen" / "data" / "static_matrix.toml"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=2, help="training seeds per cell (default 2)")
    p.add_argument("--popsize", type=int, default=8)
    p.add_argument("--max-iter", type=int, default=15)
    p.add_argument("--quick", action="store_true", help="the reduced matrix; writes nothing to quadgen/data")
    args = p.parse_args()
    params = load_params()
    seeds = range(TRAINING_SEED_BASE, TRAINING_SEED_BASE + args.seeds)
    matrix = (QUICK if args.quick else FULL).subset(seeds=seeds)
    t0, c0 = time.perf_counter(), time.process_time()
    res = optimize_matrix_static(params, matrix, popsize=args.popsize, max_iter=args.max_iter)
    out = {**asdict(res), "popsize": args.popsize, "max_iter": args.max_iter,
           "timing": {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                      "load_average_1_5_15": list(os.getloadavg()), "cpus": os.cpu_count()},
           "units": {"mean_change_pct": "% vs manual, mean over cells (training seeds)",
                     "worst_change_pct": "%", "wall_s": "s", "action": "1 (eq 22's n)"}}
    if not args.quick:
        gains = np.array([res.gains[n] for n in layout.GAINS])
        save_gains(GAINS_FILE, gains, comment=(
            f"The best single static gain set for the robustness matrix (bench/static_matrix.py): CMA-ES on the "
            f"mean relative RMSE over {len(res.conditions)} conditions x {len(res.trajectories)} trajectories x "
            f"{len(res.mismatches)} mismatches, training seeds {res.seeds}: {res.mean_change_pct:+.2f} % vs manual "
            f"(worst cell {res.worst_change_pct:+.2f} %), action {res.action}"))
        out["file"] = "quadgen/data/static_matrix.toml"
    write_json("static_matrix_quick.json" if args.quick else "static_matrix.json", out)
    print(f"static matrix optimum: {res.mean_change_pct:+.2f} % vs manual (worst {res.worst_change_pct:+.2f} %), "
          f"n = {[round(v, 3) for v in res.action]}, {res.wall_s:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
