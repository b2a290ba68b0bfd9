"""Does a cell flown faster than real time give the figures of real time?  The square, stock PX4 and
quadgen's deployed controller, N runs at each PX4_SIM_SPEED_FACTOR, side by side on this machine:
bench/results/px4_speed_factor.json (docs/px4_sih.md, "The matrix").

    .venv/bin/python bench/px4_speed_factor.py --px4 PX4_TREE_OUT [--speeds 1 4 8] [--repeat 3]
    .venv/bin/python bench/px4_speed_factor.py --summarise     # the runs already in the runs folder

SIH steps in lockstep with PX4 (``px4_lockstep_wait_for_components``): a faster factor shortens the
wall time of each step, not the simulated physics, so the figures may differ only by SIH's noise and
thread timing (which is why every cell has several runs).  Each speed's runs are one `quadgen px4`
result in bench/results/px4_speed_factor_runs/speed<N>.json; the summary gives per speed and
controller the median and spread of the settled position RMSE (estimate and truth), the first time
within 0.3 m, the attitude error RMSE, the runs that passed, and the wall time of the speed's runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from quadgen.cli import main as quadgen_main
from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps
from quadgen.model.params import DEPLOYED
from quadgen.px4.cells import median_or_none

RESULTS = Path(__file__).resolve().parent / "results"
RUNS = RESULTS / "px4_speed_factor_runs"
FIGURES = {"position_rmse_m": ("steps", "median_settled_rmse_m"),
           "position_rmse_truth_m": ("steps", "median_settled_rmse_truth_m"),
           "first_within_0p3m_s": ("steps", "median_first_within_0p3m_s"),
           "att_err_rmse_rad": (None, "att_err_rmse_rad")}


def _figure(run: dict[str, Any], where: tuple[str | None, str]) -> float | None:
    block = (run.get(where[0]) or {}) if where[0] else run
    return block.get(where[1])


def summarise(files: list[Path]) -> dict[str, Any]:
    rows = []
    for f in sorted(files, key=lambda p: float(p.stem.removeprefix("speed"))):
        res = json.loads(f.read_text())
        speed = float(res["mission"]["speed"])
        for g in sorted({r["gains"] for r in res["runs"]}):
            runs = [r for r in res["runs"] if r["gains"] == g]
            row: dict[str, Any] = {"speed": speed, "controller": g, "runs": len(runs),
                                   "passed_runs": sum(bool(r.get("passed")) for r in runs),
                                   "wall_s": res.get("wall_s")}
            for key, where in FIGURES.items():
                vals = [_figure(r, where) for r in runs if r.get("passed")]
                row[key] = median_or_none(vals)
                got = [v for v in vals if v is not None]
                row[f"{key}_spread"] = [min(got), max(got)] if got else None
            rows.append(row)
    return {"px4": None, "mission": "square", "rows": rows}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench/px4_speed_factor.py", description=__doc__.splitlines()[0])
    ap.add_argument("--px4", default=None, help="the px4-tree OUT folder (default $PX4_DIR)")
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 4.0, 8.0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--summarise", action="store_true", help="no flights: summarise the runs folder")
    ap.add_argument("--out", type=Path, default=RESULTS / "px4_speed_factor.json")
    a = ap.parse_args(argv)
    RUNS.mkdir(parents=True, exist_ok=True)
    if not a.summarise:
        for s in a.speeds:
            out = RUNS / f"speed{s:g}.json"
            t0 = time.monotonic()
            code = quadgen_main(["px4", *(["--px4", a.px4] if a.px4 else []), "--controller", "stock", DEPLOYED,
                                 "--mission", "square", "--lag", "0.05", "--speed", f"{s:g}", "--repeat",
                                 str(a.repeat), "--no-build", "--out", str(out)])
            if code == 2:
                return 2
            res = json.loads(out.read_text())
            res["wall_s"] = round(time.monotonic() - t0, 1)
            write_text(out, dumps(res, indent=2) + "\n")
    files = list(RUNS.glob("speed*.json"))
    if not files:
        print(f"px4_speed_factor: error: no runs in {RUNS}", file=sys.stderr)
        return 2
    rec = summarise(files)
    rec["px4"] = json.loads(files[0].read_text()).get("px4")
    write_text(a.out, dumps(rec, indent=2) + "\n")
    for r in rec["rows"]:
        print(f"speed {r['speed']:>4g} {r['controller']:8s} runs {r['passed_runs']}/{r['runs']} wall {r['wall_s']} s  "
              + "  ".join(f"{k} {r[k]} {r[k + '_spread']}" for k in FIGURES))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
