"""The PX4 comparison's record from `quadgen px4` results: bench/results/px4_vs_stock.json + .png.

    .venv/bin/python bench/px4_vs_stock.py RESULT.json [RESULT.json ...] [--out bench/results/px4_vs_stock.json]

Each RESULT is one `quadgen px4 --out` file (one mission); their cells (quadgen/px4/cells.py) are
merged, the quadgen / stock ratios of position RMSE (settled windows) and of the time to 0.3 m
computed per cell, and their medians over the cells printed (docs/px4_sih.md, "The PX4 comparison").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps
from quadgen.px4.cells import cells
from quadgen.px4.figure import ratio_figure

RESULTS = Path(__file__).resolve().parent / "results"


def merge(paths: list[Path]) -> dict[str, Any]:
    out: dict[str, Any] = {"px4": None, "sources": [], "cells": []}
    runs: dict[str, list[dict[str, Any]]] = {}
    for p in paths:
        res = json.loads(p.read_text())
        source = res.get("trajectory", {}).get("source", "")
        mission = source if source in ("square", "figure8") else "circle"
        out["px4"] = out["px4"] or res.get("px4")
        out["sources"].append({"file": p.name, "mission": mission, "runs": len(res.get("runs", []))})
        runs.setdefault(mission, []).extend(res.get("runs", []))   # the runs of one cell may span files
    for mission, rs in runs.items():
        out["cells"] += cells({"runs": rs}, mission)
    for c in out["cells"]:
        stock = next((s for s in out["cells"] if s["controller"] == "stock" and s["mission"] == c["mission"]
                      and s["vehicle"] == c["vehicle"]), None)
        if stock is None or c["controller"] == "stock":
            continue
        if c["position_rmse_m"] is not None and stock["position_rmse_m"]:
            c["position_rmse_vs_stock"] = round(c["position_rmse_m"] / stock["position_rmse_m"], 3)
        c["stock_time_to_0p3m_s"] = stock["time_to_0p3m_s"]
    ratios = [c["position_rmse_vs_stock"] for c in out["cells"] if "position_rmse_vs_stock" in c]
    out["median_position_rmse_vs_stock"] = round(float(np.median(ratios)), 3) if ratios else None
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench/px4_vs_stock.py", description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=RESULTS / "px4_vs_stock.json")
    ap.add_argument("--note", action="append", default=[], help="a line for the record's notes (repeatable)")
    a = ap.parse_args(argv)
    for p in a.results:
        if not p.is_file():
            print(f"px4_vs_stock: error: {p}: no such result file", file=sys.stderr)
            return 2
    rec = merge(a.results)
    rec["notes"] = a.note
    write_text(a.out, dumps(rec, indent=2) + "\n")
    ratio_figure(rec["cells"], a.out.with_suffix(".png"))
    for c in rec["cells"]:
        print(f"{c['mission']:7s} {c['vehicle']} {c['controller']:15s} runs {c['runs']} lost {c['lost_control_runs']} "
              f"landed {c['landed_and_disarmed_runs']} pos RMSE {c['position_rmse_m']} m (truth "
              f"{c['position_rmse_truth_m']}) t0.3 {c['time_to_0p3m_s']} s tilt {c['max_tilt_deg']}"
              + (f"  x{c['position_rmse_vs_stock']} of stock" if "position_rmse_vs_stock" in c else ""))
    print(f"median over cells of quadgen / stock position RMSE: {rec['median_position_rmse_vs_stock']}")
    print(f"wrote {a.out} and {a.out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
