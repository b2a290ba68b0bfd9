"""The compressed actor the C flies against the float actor, on the flights of the robustness matrix.

The shipped default agent (quadgen/data/default_agent.pt.actor.json, through its run-time guard as
deployed) flies cells of the robustness matrix (quadgen.robustness.matrix.FULL: 9 conditions x 4
trajectories x 4 vehicle mismatches, 8 paired seeds) twice on the same seeds.  By default a
representative selection, :data:`SELECTION` (every condition on the paper's trajectory, and the other
three trajectories in the hardest condition, ``outdoor``: 12 of the 36 condition x trajectory groups,
48 of the 144 cells, every mismatch and seed in each; about 5 minutes on a loaded 2-core machine);
``--full`` the whole matrix, ``--quick`` the reduced one (a check of the script).

The two actors: the float actor (eqs 24-25 in double, quadgen.codegen.actor_arrays) and the
compressed actor of the generated C (int8 weights, quadgen.codegen.actor_quant, its numpy reference:
the C is within 1.5e-4 of it, quadgen.codegen.actor_bound), both the policy of
``quadgen.codegen.actor_quant.policy``; the flights are those of ``quadgen robustness``
(quadgen.robustness.runner.fly_group's agent column).  Per cell: the RMSE of ||e_eta|| of both (mean
over the seeds), their relative difference, the largest per-seed relative difference; over the
compressed flights, the largest difference of the actions from the float actor's on the same
observations.  Acceptance: |relative difference| < 0.1 % in every cell.  Writes
bench/results/actor_compression.json.

    .venv/bin/python bench/actor_compression.py [--full | --quick] [--name actor_compression]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import check_name, write_json  # noqa: E402

from quadgen.codegen.actor_arrays import actor_forward_numpy  # noqa: E402
from quadgen.codegen.actor_quant import compress, policy  # noqa: E402
from quadgen.codegen.render import default_actor  # noqa: E402
from quadgen.io import jsonout  # noqa: E402
from quadgen.model import load_params  # noqa: E402
from quadgen.robustness.matrix import FULL, QUICK  # noqa: E402
from quadgen.robustness.runner import load_candidate, mismatch_plants  # noqa: E402
from quadgen.sim.conditions.scenarios import get_scenario  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.scoring.metrics import rmse  # noqa: E402

#: The acceptance: relative RMSE difference in every cell, in %.
ACCEPT_PCT = 0.1
#: The default selection of (condition, trajectory) groups of the full matrix (module docstring).
SELECTION: tuple[tuple[str, str], ...] = (
    *((c, "paper") for c in FULL.conditions), *(("outdoor", t) for t in FULL.trajectories if t != "paper"))


def _rmse(log, m: int, k: int) -> np.ndarray:
    """(mismatches, seeds) RMSE of ||e_eta||, NaN for a diverged flight (as quadgen robustness)."""
    values = np.asarray(rmse(log.agent_err.T), dtype=float)
    diverged = getattr(log, "diverged", None)
    if diverged is not None:
        values = np.where(diverged, np.nan, values)
    return values.reshape(m, k)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size = p.add_mutually_exclusive_group()
    size.add_argument("--full", action="store_true", help="every cell of the robustness matrix")
    size.add_argument("--quick", action="store_true", help="the reduced matrix (a check of the script)")
    p.add_argument("--name", default="actor_compression", help="results name: bench/results/NAME.json")
    args = p.parse_args()
    check_name(args.name + ".json")
    params = load_params()
    matrix = QUICK if args.quick else FULL
    groups = ([(c, t) for c in matrix.conditions for t in matrix.trajectories] if args.quick or args.full
              else list(SELECTION))
    weights = default_actor()
    guard = load_candidate(None, params).guard
    compressed = compress(weights.arrays)
    policies = {"float": policy(weights.arrays, weights.observation, compressed=False),
                "compressed": policy(weights.arrays, weights.observation, compressed=True)}
    m, k = len(matrix.mismatches), len(matrix.seeds)
    seeds = [int(s) for s in matrix.seeds] * m
    print(f"actor compression: {weights.source}, {len(groups) * m} cells x {k} seeds", file=sys.stderr)
    cells, walls = [], {"float": 0.0, "compressed": 0.0}
    worst_action = 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    for condition, trajectory in groups:
        flight = make_flight(params, condition, trajectory, m * k, "c")
        flight.set_plant(mismatch_plants(params, matrix.mismatches, k))
        out = {}
        for name, pol in policies.items():
            seen: list[np.ndarray] = []

            def act(obs, pol=pol, seen=seen):
                seen.append(np.array(obs, dtype=float))
                return pol(obs)

            act.observation = pol.observation  # type: ignore[attr-defined]
            t = time.perf_counter()
            out[name] = _rmse(fly(flight, seeds, policy=act, guard=guard), m, k)
            walls[name] += time.perf_counter() - t
            if name == "compressed":
                obs = np.concatenate(seen)
                diff = np.abs(policies["compressed"](obs) - actor_forward_numpy(weights.arrays, obs))
                worst_action = max(worst_action, float(np.max(diff)))
        for j, mismatch in enumerate(matrix.mismatches):
            f, c = out["float"][j], out["compressed"][j]
            per_seed = 100.0 * (c / f - 1.0)
            cells.append({
                "condition": get_scenario(condition).name, "trajectory": trajectory, "mismatch": mismatch,
                "seeds": k, "float_rmse": float(np.mean(f)), "compressed_rmse": float(np.mean(c)),
                "rel_diff_pct": float(100.0 * (np.mean(c) / np.mean(f) - 1.0)),
                "max_abs_seed_rel_diff_pct": float(np.max(np.abs(per_seed))),
            })
        print(f"  {condition} x {trajectory}: max |rel diff| "
              f"{max(abs(c['rel_diff_pct']) for c in cells[-m:]):.4f} % "
              f"({time.perf_counter() - t0:.0f} s in all)", file=sys.stderr)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    worst = max(abs(c["rel_diff_pct"]) for c in cells)
    result = {
        "actor": weights.source, "weights_digest": compressed.digest,
        "compressed_data_bytes": compressed.data_bytes(), "float_data_bytes": 4 * sum(
            a.size for a in weights.arrays.values()),
        "matrix": "quick" if args.quick else "full" if args.full else "selection",
        "groups": [[get_scenario(c).name, t] for c, t in groups],
        "mismatches": list(matrix.mismatches), "seeds": [int(s) for s in matrix.seeds], "guard": guard is not None,
        "acceptance_pct": ACCEPT_PCT,
        "summary": {
            "cells": len(cells), "max_abs_rel_diff_pct": worst,
            "mean_rel_diff_pct": float(np.mean([c["rel_diff_pct"] for c in cells])),
            "max_abs_seed_rel_diff_pct": max(c["max_abs_seed_rel_diff_pct"] for c in cells),
            "max_action_diff": worst_action, "pass": bool(worst < ACCEPT_PCT),
        },
        "cells": cells,
        "timing": {"wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "flight_wall_s": {n: round(v, 1) for n, v in
                                                                                      walls.items()},
                   "load_average_1_5_15": [round(v, 2) for v in os.getloadavg()], "cpus": os.cpu_count()},
        "units": {"float_rmse": "rad", "compressed_rmse": "rad", "rel_diff_pct": "%", "max_action_diff": "action",
                  "wall_s": "s"},
    }
    path = write_json(args.name + ".json", jsonout.strict(result))
    s = result["summary"]
    print(f"{len(cells)} cells: max |relative RMSE difference| {s['max_abs_rel_diff_pct']:.4f} % (per seed "
          f"{s['max_abs_seed_rel_diff_pct']:.4f} %), actions within {s['max_action_diff']:.3g} of the float actor; "
          f"{'PASS' if s['pass'] else 'FAIL'} (< {ACCEPT_PCT} %); wall {wall:.0f} s; written {path}")
    return 0 if s["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
