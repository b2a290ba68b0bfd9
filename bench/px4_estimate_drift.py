"""SIH's EKF2 estimate against SIH's truth after the 8 m step of the step-and-RTL mission, for the runs
of the PX4 matrix whose ULogs are kept: bench/results/px4_estimate_drift.json (docs/px4_sih.md, "What
limits both").

    .venv/bin/python bench/px4_estimate_drift.py --logs KEEP_DIR [--controller cascade]

Per run, at 1, 3, 5, 7, 9 and 10 s after the step: the velocity error of the estimate (estimate -
truth, m/s, x and y) and the heading error (rad).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.px4 import ulog_metrics as um  # noqa: E402
from quadgen.sim.engine.attitude import quat_to_euler_zyx  # noqa: E402
from quadgen.sim.reference.angles import wrap  # noqa: E402

RUNS = Path(__file__).resolve().parent / "results" / "px4_vs_stock_runs"
TIMES_S = (1.0, 3.0, 5.0, 7.0, 9.0, 10.0)


def _yaw(log: um.FlightLogFile, topic: str) -> tuple[np.ndarray, np.ndarray]:
    d = log.data(topic)
    q = np.column_stack([np.asarray(d[f"q[{i}]"], dtype=float) for i in range(4)])
    return np.asarray(um.boot_s(log, log.times(topic))), quat_to_euler_zyx(q)[:, 2]


def one(run: dict, logs: Path) -> dict | None:
    found = list((logs / run["workdir"]).rglob(run["ulog"] or "-"))
    if not found:
        return None
    log = um.load(found[0])
    t0 = run["mission"]["phases"]["offboard"]["t_start"] + 2.0          # the step: lead hover 2 s
    lp, gt = log.data("vehicle_local_position"), log.data("vehicle_local_position_groundtruth")
    te = np.asarray(um.boot_s(log, log.times("vehicle_local_position")))
    tg = np.asarray(um.boot_s(log, log.times("vehicle_local_position_groundtruth")))
    ta, ya = _yaw(log, "vehicle_attitude")
    tt, yt = _yaw(log, "vehicle_attitude_groundtruth")
    out = []
    for s in TIMES_S:
        t = t0 + s
        out.append({"t_after_step_s": s,
                    "vel_err_mps": [round(float(np.interp(t, te, lp[k]) - np.interp(t, tg, gt[k])), 3)
                                    for k in ("vx", "vy")],
                    "heading_err_rad": round(float(wrap(np.interp(t, ta, ya) - np.interp(t, tt, yt))), 3)})
    return {"file": run["_file"], "samples": out}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench/px4_estimate_drift.py", description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=Path, required=True, help="the matrix's --keep folder (the runs' ULogs)")
    ap.add_argument("--controller", default="cascade")
    a = ap.parse_args(argv)
    rows = []
    for f in sorted(RUNS.glob(f"step_rtl__nominal__{a.controller}__[0-9].json")):
        run = json.loads(f.read_text()) | {"_file": f.name}
        r = one(run, a.logs)
        if r is not None:
            rows.append(r)
            print(f.name, [(s["t_after_step_s"], s["vel_err_mps"], s["heading_err_rad"]) for s in r["samples"]])
    if not rows:
        print(f"px4_estimate_drift: error: no ULog of those runs under {a.logs}", file=sys.stderr)
        return 2
    print(f"wrote {write_json('px4_estimate_drift.json', {'controller': a.controller, 'runs': rows})}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
