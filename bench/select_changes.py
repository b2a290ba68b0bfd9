"""Choose the checkpoint of a training run on changing conditions (configs/robust_changes.toml) on the
cells it must win: the adaptation study's (bench/adaptation_varying.py, docs/adaptation.md).

``quadgen train`` picks best.pt on the paper's task only.  Here every ``--every``-th checkpoint of the
run (it keeps them all: ``keep_checkpoints = 0``) flies every cell of the adaptation study (each
condition pinned to its named change, the paper's controller, on the paper's circuit and the
figure-eight) on the *selection* seeds (``10_000 + i``: disjoint from training, from the searches'
``1000 + i`` and from the study's evaluation seeds ``200 + i``), through the run-time guard's
loop-health signals (no envelope yet: it is measured for the chosen checkpoint).  Per checkpoint: the
paired change against the matrix-wide static set, mean over cells and worst cell.

Rule: the checkpoint with the best mean change among those whose worst cell is at most ``--margin``
percent worse than the static set; if none is, the one with the best worst cell.  Writes
bench/results/NAME.json with every checkpoint's figures and the choice.

    .venv/bin/python bench/select_changes.py RUN_DIR|CHECKPOINT [--every 4] [--seeds 4] [--name select_changes]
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
from adaptation_varying import cell_flight, cell_list, fly_phases  # noqa: E402

from quadgen.deploy.envelope import guard_arrays  # noqa: E402
from quadgen.model import layout, load_params  # noqa: E402
from quadgen.rl import load_actor  # noqa: E402
from quadgen.rl.evaluate import actor_policy  # noqa: E402
from quadgen.rl.shipped import shipped  # noqa: E402
from quadgen.robustness.runner import one_torch_thread  # noqa: E402
from quadgen.sim.conditions.gains_file import action_for_gains, load_gains  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.scoring.metrics import rmse  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="run folder holding ckpt_*.pt, or one checkpoint (e.g. the shipped agent)")
    p.add_argument("--every", type=int, default=4, help="fly every K-th checkpoint (the last always)")
    p.add_argument("--seeds", type=int, default=4, help="selection seeds per cell (default 4)")
    p.add_argument("--margin", type=float, default=0.5, help="worst cell at most this many %% worse than static")
    p.add_argument("--name", default="select_changes", help="results name: bench/results/NAME.json")
    args = p.parse_args()
    name = check_name(args.name + ".json")
    flown = checkpoints_to_fly(args.run, args.every)
    if not flown or args.seeds < 1:
        print(f"select_changes: no ckpt_*.pt in {args.run}, or --every/--seeds below 1", file=sys.stderr)
        return 2
    params = load_params()
    static_n = action_for_gains(load_gains(shipped("static_matrix.toml"), params), params)
    seeds = list(range(SELECTION_SEED_BASE, SELECTION_SEED_BASE + args.seeds))
    cells = cell_list()
    flights = [cell_flight(params, c[0], c[1], c[2], traj, len(seeds)) for c, traj in cells]
    tile = np.tile(static_n, (len(seeds), 1))
    t0 = time.perf_counter()
    static = [fly_phases(f, seeds, tile, tile)[0] for f in flights]
    rows = []
    with one_torch_thread():
        for path in flown:
            policy = actor_policy(load_actor(path, obs_dim=layout.N_OBS, act_dim=layout.N_TUNED))
            change = []
            for f, s in zip(flights, static, strict=True):
                agent = rmse(fly(f, seeds, policy=policy, guard=guard_arrays(path)).agent_err.T)
                change.append(float(np.mean(agent / s - 1.0) * 100))
            rows.append({"checkpoint": path.name, "mean_vs_static_pct": float(np.mean(change)),
                         "worst_vs_static_pct": float(np.max(change)),
                         "by_cell_pct": {f"{c[0]} x {traj}": v for (c, traj), v in zip(cells, change, strict=True)}})
            print(f"{path.name}: mean {rows[-1]['mean_vs_static_pct']:+.2f} %, worst "
                  f"{rows[-1]['worst_vs_static_pct']:+.2f} % ({time.perf_counter() - t0:.0f} s)", flush=True)
    best = choose(rows, "mean_vs_static_pct", "worst_vs_static_pct", args.margin)
    write_json(name, {
        "run": args.run.name, "seeds": seeds, "cells": [f"{c[0]} x {t}" for c, t in cells],
        "against": "quadgen/data/static_matrix.toml",
        "rule": f"best mean among worst cell <= +{args.margin} % vs static, else best worst cell", "chosen": best,
        "checkpoints": rows, "wall_s": round(time.perf_counter() - t0, 1),
        "load_average_1_5_15": list(os.getloadavg()),
        "units": {"mean_vs_static_pct": "% vs the matrix-wide static set (mean over cells of the per-seed mean)"}})
    print(f"chosen: {best['checkpoint']} (mean {best['mean_vs_static_pct']:+.2f} %, "
          f"worst {best['worst_vs_static_pct']:+.2f} %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
