"""The shipped actor on the deployed controller's gains in quadgen sitl (the compiled autopilot against
the Python plant), on the paper's task at 50, 80 and 120 ms of motor lag, against the same gains
static and against the paper's gains: bench/results/agent_on_cascade_sitl.json (docs/px4_sih.md).

    .venv/bin/python bench/agent_on_cascade_sitl.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.deploy.export import checkpoint_actor  # noqa: E402
from quadgen.deploy.sitl import run_sitl  # noqa: E402
from quadgen.model.params import load_controller  # noqa: E402
from quadgen.px4.sitl_compare import baked_actor_source  # noqa: E402
from quadgen.sim.conditions.scenarios import ScenarioConfig  # noqa: E402
from quadgen.sim.reference.trajectories import get_trajectory  # noqa: E402

LAGS_S = (0.05, 0.08, 0.12)


def main() -> int:
    actor = checkpoint_actor(baked_actor_source())
    rows = []
    for name in ("paper", "cascade"):
        p = load_controller(name)
        for lag in LAGS_S:
            row = {"controller": name, "motor_tau_s": lag}
            for on in (False, True):
                r = run_sitl(actor.arrays, p, scenario=ScenarioConfig(name=f"lag{lag:g}", motor_tau_s=lag),
                             trajectory=get_trajectory("paper", p.trajectory), actor_enabled=on, feedforward=True,
                             observation=actor.observation)
                e = r.err_norm[np.isfinite(r.err_norm)]
                row["agent" if on else "static"] = {"att_err_rmse_rad": round(float(np.sqrt(np.mean(e ** 2))), 5),
                                                    "att_err_max_rad": round(float(np.max(np.abs(e))), 4)}
            rows.append(row)
            print(f"{name:8s} {lag:5g} s  static {row['static']['att_err_rmse_rad']:.4f} rad  "
                  f"agent {row['agent']['att_err_rmse_rad']:.4f} rad")
    print(f"wrote {write_json('agent_on_cascade_sitl.json', {'actor': Path(str(actor.source)).name, 'rows': rows})}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
