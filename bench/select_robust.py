"""Choose the shipped checkpoint of a robust training run on the randomised conditions it must fly.

``quadgen train`` picks best.pt on the paper's task only.  A robust agent must hold in every cell of
the robustness matrix, so its checkpoints (the run keeps them all: ``keep_checkpoints = 0``) are
flown here over the matrix's conditions, trajectories and mismatches on the *selection* seeds
(``10_000 + i``, those of best.pt: disjoint from training, 1000 + i of the static search and the
matrix's 4e9 + i), through the run-time guard's loop-health signals (no envelope yet: it is measured
for the chosen checkpoint).  Per checkpoint: the mean and the worst cell of the paired change vs manual.

Rule: the checkpoint with the best mean change among those whose worst cell is at least ``--margin``
points better than manual; if none is, the one with the best worst cell.  Writes
bench/results/NAME.json with every checkpoint's figures and the choice.

    .venv/bin/python bench/select_robust.py RUN_DIR [--every 4] [--seeds 2] [--name select_robust]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _checkpoints import SELECTION_SEED_BASE, checkpoints_to_fly, choose  # noqa: E402
from _results import check_name, write_json  # noqa: E402

from quadgen.deploy.envelope import guard_arrays  # noqa: E402
from quadgen.model import layout, load_params  # noqa: E402
from quadgen.rl import load_actor  # noqa: E402
from quadgen.rl.evaluate import actor_policy  # noqa: E402
from quadgen.robustness.matrix import FULL  # noqa: E402
from quadgen.robustness.runner import one_torch_thread  # noqa: E402
from quadgen.robustness.static_opt import matrix_cost, policy_cost  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="run folder holding ckpt_*.pt")
    p.add_argument("--every", type=int, default=4, help="fly every K-th checkpoint (the last always)")
    p.add_argument("--seeds", type=int, default=2, help="selection seeds per cell (default 2)")
    p.add_argument("--margin", type=float, default=0.5, help="worst cell at least this many %% better than manual")
    p.add_argument("--name", default="select_robust", help="results name: bench/results/NAME.json")
    args = p.parse_args()
    name = check_name(args.name + ".json")
    chosen_paths = checkpoints_to_fly(args.run, args.every)
    if not chosen_paths:
        print(f"select_robust: no ckpt_*.pt in {args.run} (or --every below 1)", file=sys.stderr)
        return 2
    params = load_params()
    matrix = FULL.subset(seeds=range(SELECTION_SEED_BASE, SELECTION_SEED_BASE + args.seeds))
    t0 = time.perf_counter()
    manual = matrix_cost(params, matrix, np.zeros((1, layout.N_TUNED)))[0]
    rows = []
    with one_torch_thread():
        for path in chosen_paths:
            policy = actor_policy(load_actor(path, obs_dim=layout.N_OBS, act_dim=layout.N_TUNED))
            cells = policy_cost(params, matrix, policy, guard=guard_arrays(path))
            rel = (cells / manual - 1.0) * 100
            by_traj = rel.reshape(len(matrix.conditions), len(matrix.trajectories), len(matrix.mismatches))
            rows.append({"checkpoint": path.name, "mean_change_pct": float(rel.mean()),
                         "worst_change_pct": float(rel.max()), "cells_worse": int(np.sum(rel > 0)),
                         "by_trajectory_pct": {t: float(by_traj[:, j].mean())
                                               for j, t in enumerate(matrix.trajectories)}})
            print(f"{path.name}: mean {rows[-1]['mean_change_pct']:+.2f} %, worst {rows[-1]['worst_change_pct']:+.2f} %"
                  f", {rows[-1]['cells_worse']} cells worse ({time.perf_counter() - t0:.0f} s)", flush=True)
    best = choose(rows, "mean_change_pct", "worst_change_pct", -args.margin)
    write_json(name, {
        "run": args.run.name, "observation": getattr(load_actor(chosen_paths[-1]), "observation", "paper"),
        "seeds": [int(s) for s in matrix.seeds], "conditions": list(matrix.conditions),
        "trajectories": list(matrix.trajectories), "mismatches": list(matrix.mismatches),
        "rule": f"best mean among worst cell <= -{args.margin} %, else best worst cell", "chosen": best,
        "checkpoints": rows, "wall_s": time.perf_counter() - t0, "load_average_1_5_15": list(os.getloadavg()),
        "units": {"mean_change_pct": "% vs manual (mean over cells)", "worst_change_pct": "%"}})
    print(f"chosen: {best['checkpoint']} (mean {best['mean_change_pct']:+.2f} %, "
          f"worst {best['worst_change_pct']:+.2f} %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
