"""The compiled flight C (controller + baked actor + run-time guard, float) in cells of the robustness matrix,
against the Python figures of the same cells.

``quadgen sitl`` flies the generated autopilot with the shipped default agent's actor baked in; the
robustness matrix flies the same agent in Python (float32 torch actor, float64 simulator) through the
generated guard.  For a few cells (condition x trajectory x mismatch) and the matrix's first seeds,
both are flown on the same seed; the JSON holds both RMSEs per flight and their relative difference.

    .venv/bin/python bench/sitl_cells.py [--seeds 2] [--name sitl_cells]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _results import check_name, write_json  # noqa: E402

from quadgen.deploy.envelope import guard_arrays  # noqa: E402
from quadgen.deploy.export import checkpoint_actor  # noqa: E402
from quadgen.deploy.sitl import run_sitl  # noqa: E402
from quadgen.model import layout, load_params  # noqa: E402
from quadgen.rl import load_actor  # noqa: E402
from quadgen.rl.evaluate import actor_policy  # noqa: E402
from quadgen.rl.shipped import DEFAULT_AGENT  # noqa: E402
from quadgen.robustness.matrix import MISMATCHES, SEED_BASE  # noqa: E402
from quadgen.robustness.runner import one_torch_thread  # noqa: E402
from quadgen.sim.conditions.plant_params import scaled_plant  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.scoring.metrics import rmse  # noqa: E402

#: The cells flown: one per trajectory, across conditions and mismatches.
CELLS = (
    ("nominal", "paper", "none"),
    ("wind5", "circle_heading", "mass+20"),
    ("sensor_noise", "figure8", "inertia+30"),
    ("outdoor", "waypoints", "mass_inertia-15"),
)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=2, help="matrix seeds per cell (default 2)")
    p.add_argument("--name", default="sitl_cells", help="results name: bench/results/NAME.json")
    args = p.parse_args()
    name = check_name(args.name + ".json")
    params = load_params()
    shipped = checkpoint_actor(DEFAULT_AGENT)
    arrays, source = shipped.arrays, shipped.source
    policy = actor_policy(load_actor(DEFAULT_AGENT, obs_dim=layout.N_OBS, act_dim=layout.N_TUNED))
    guard = guard_arrays(DEFAULT_AGENT)
    rows = []
    t0 = time.perf_counter()
    with one_torch_thread():
        for condition, trajectory, mismatch in CELLS:
            plant = scaled_plant(params, *MISMATCHES[mismatch])
            for seed in range(SEED_BASE, SEED_BASE + args.seeds):
                c = run_sitl(arrays, params, condition, seed=seed, trajectory=trajectory, plant=plant,
                             observation=shipped.observation)
                flight = make_flight(params, condition, trajectory, 1, "c", plant=plant)
                py = float(rmse(fly(flight, [seed], policy=policy, guard=guard).agent_err.T)[0])
                rows.append({"condition": condition, "trajectory": trajectory, "mismatch": mismatch, "seed": seed,
                             "sitl_rmse": c.rmse, "python_rmse": py, "relative_difference": abs(c.rmse / py - 1.0),
                             "status_counts": c.status_counts})
                print(f"{condition} x {trajectory} x {mismatch} seed {seed}: sitl {c.rmse:.6e}, python {py:.6e} "
                      f"({rows[-1]['relative_difference']:.2e})", flush=True)
    worst = max(r["relative_difference"] for r in rows)
    write_json(name, {"agent": source, "observation": shipped.observation, "cells": rows,
                      "max_relative_difference": worst,
                      "wall_s": time.perf_counter() - t0, "load_average_1_5_15": list(os.getloadavg()),
                      "units": {"sitl_rmse": "rad", "python_rmse": "rad", "relative_difference": "1"}})
    print(f"largest relative difference {worst:.2e}")
    return 0 if np.isfinite(worst) else 1


if __name__ == "__main__":
    raise SystemExit(main())
