"""The robustness matrix of an agent: 9 conditions x 4 trajectories x 4 vehicle mismatches, 8 paired seeds.

The shipped default agent (quadgen/data/default_agent.pt, through its run-time guard as deployed) against
the manual gains and quadgen/data/static_matrix.toml (the best single static set for the whole matrix,
bench/static_matrix.py), on the matrix of quadgen.robustness.matrix.FULL:
the baseline a robust agent must beat.  Writes bench/results/robustness.json (the JSON of
``quadgen robustness`` plus the wall and CPU time and the load of the machine) and
bench/results/robustness.png (the heat map).

    .venv/bin/python bench/robustness.py [CANDIDATE] [--static FILE] [--no-guard] [--quick] [--name robustness]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import RESULTS_DIR, check_name, write_json  # noqa: E402

from quadgen.io import jsonout  # noqa: E402
from quadgen.model import load_params  # noqa: E402
from quadgen.rl.shipped import shipped_static  # noqa: E402
from quadgen.robustness.matrix import FULL, QUICK  # noqa: E402
from quadgen.robustness.report import heatmap, report  # noqa: E402
from quadgen.robustness.runner import load_candidate, run_matrix  # noqa: E402
from quadgen.sim.conditions.gains_file import load_gains  # noqa: E402
from quadgen.sim.conditions.scenarios import get_scenario  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("candidate", nargs="?", type=Path, default=None, help="checkpoint or gains TOML (default agent)")
    p.add_argument("--static", type=Path, default=None, help="static gains (default static_matrix.toml)")
    p.add_argument("--no-guard", action="store_true", help="the agent's raw policy, without its run-time guard")
    p.add_argument("--quick", action="store_true", help="the reduced matrix (a check of the script)")
    p.add_argument("--name", default="robustness", help="results name: bench/results/NAME.json and NAME.png")
    args = p.parse_args()
    check_name(args.name + ".json")
    params = load_params()
    matrix = QUICK if args.quick else FULL
    candidate = load_candidate(args.candidate, params, guard=not args.no_guard)
    static_path = args.static if args.static is not None else shipped_static("matrix")
    static = load_gains(static_path, params)
    names = {c: get_scenario(c).name for c in matrix.conditions}
    print(f"robustness matrix: {candidate.name}, {matrix.cells} cells x {len(matrix.seeds)} seeds", file=sys.stderr)
    t0, c0 = time.perf_counter(), time.process_time()
    groups = run_matrix(params, matrix, candidate, static, progress=lambda line: print(f"  {line}", file=sys.stderr))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    result = report(groups, matrix, candidate, Path(static_path).name, wall, names)
    result["timing"] = {
        "cpu_s": round(cpu, 1), "load_average_1_5_15": [round(v, 2) for v in os.getloadavg()],
        "cpus": os.cpu_count(), "flights": 3 * len(groups),
        "vehicles_per_flight": len(matrix.seeds) * len(matrix.mismatches),
        "per_condition_s": {names[c]: round(sum(sum(g.wall_s.values()) for g in groups if g.condition == c), 1)
                            for c in matrix.conditions},
    }
    result["units"] = {**result["units"], "cpu_s": "s", "per_condition_s": "s"}
    path = write_json(args.name + ".json", jsonout.strict(result))
    png = heatmap(result, RESULTS_DIR / f"{args.name}.png")
    s = result["summary"]
    print(f"{candidate.name}: mean change vs manual {s['mean_agent_vs_manual_pct']:+.1f} % over {s['cells']} cells, "
          f"worse than manual in {s['worse_than_manual']}, better in {s['better_than_manual']}; vs static "
          f"{s['mean_agent_vs_static_pct']:+.1f} %, worse in {s['worse_than_static']}")
    walls = result["flight_wall_s"]
    print(f"wall {wall:.0f} s (CPU {cpu:.0f} s, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores); "
          f"flights: manual {walls['manual']:.0f} s, static {walls['static']:.0f} s, agent {walls['agent']:.0f} s")
    print(f"written {path} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
