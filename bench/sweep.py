"""A sweep file through `quadgen sweep` (local Ray), timed: its table and wall time to
bench/results/sweep_<name>.json.

    .venv/bin/python bench/sweep.py sweeps/nominal_seeds.toml [--out DIR] [--resume]
    .venv/bin/python bench/sweep.py sweeps/nominal_seeds.toml --out DIR --collect   # a sweep already run

``--collect`` runs nothing: ``DIR`` holds a finished sweep of the file (run with ``quadgen sweep``), whose
summary (and the wall time of the run that wrote it) is copied.  Per trial the JSON keeps the figures,
not the per-seed RMSEs or tracebacks (those stay in DIR/summary.json).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import check_name, write_json  # noqa: E402

from quadgen.sweep import expand, load_sweep  # noqa: E402
from quadgen.sweep.records import SweepFolder  # noqa: E402
from quadgen.sweep.runner import run_sweep, sweep_summary  # noqa: E402

_DROP = ("per_seed_rmse", "holdout_per_seed_rmse", "traceback")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="sweep folder (default runs/sweep_<name>)")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--collect", action="store_true", help="copy the summary of a sweep already run in --out")
    args = parser.parse_args()
    plan = expand(load_sweep(args.sweep))
    name = check_name(f"sweep_{plan.spec.name}.json")
    out = args.out or Path("runs") / f"sweep_{plan.spec.name}"
    if args.collect:
        folder = SweepFolder(out)
        old = json.loads((folder.root / "summary.json").read_text())
        summary = sweep_summary(plan, folder, {"wall_s": old.get("wall_s")})  # the table from the records
        if old.get("sweep") != plan.spec.name or not summary["complete"]:
            parser.error(f"{out} holds no finished sweep {plan.spec.name!r}")
    else:
        summary = run_sweep(plan, out, resume=args.resume)
    trials = [{k: v for k, v in t.items() if k not in _DROP} for t in summary["trials"]]
    row = {"sweep_file": str(args.sweep), "cpus": os.cpu_count(), "wall_s": summary.get("wall_s"),
           "span_s": summary.get("span_s"), "counts": summary["counts"], "groups": summary["groups"],
           "trials": trials}
    print({"wall_s": row["wall_s"], "span_s": row["span_s"], "counts": row["counts"]})
    print(f"wrote {write_json(name, row)}")


if __name__ == "__main__":
    main()
