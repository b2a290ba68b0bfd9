"""Replay the choice of ``best.pt`` offline for several ``select_confidence`` values.

Reads two results of ``bench/checkpoint_sweep.py`` for the same run: one on the selection flights of
``quadgen train`` (``--first-seed 10000 --eval-seeds 16``) and one on the evaluation flights.  Walks the
checkpoints in order, as training does (the first one, ``ckpt_000000`` of a run with
``select_confidence > 0``, is the first incumbent), applies :func:`quadgen.rl.selection.improves` to
their per-flight scores, and reports which checkpoint each confidence ships and how it does on the
evaluation flights.  Writes bench/results/<--name>.

    .venv/bin/python bench/selection_replay.py sweep_run_selection.json sweep_run.json --name replay_run.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import RESULTS_DIR, check_name, write_json  # noqa: E402

from quadgen.rl.selection import improves  # noqa: E402


def replay(checkpoints: list[dict], confidence: float) -> str:
    """Name of the checkpoint the rule ships: scores are minus the per-flight RMSEs."""
    best, best_scores, best_mean = "", [], -math.inf
    for ckpt in checkpoints:
        scores = -np.asarray(ckpt["per_seed_rmse"], dtype=float)
        if improves(scores, best_scores, best_mean, confidence):
            best, best_scores, best_mean = ckpt["checkpoint"], scores.tolist(), float(scores.mean())
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("selection", help="checkpoint_sweep result on the selection flights (in bench/results)")
    parser.add_argument("evaluation", help="checkpoint_sweep result on the evaluation flights (in bench/results)")
    parser.add_argument("--name", required=True, help="results file name in bench/results")
    parser.add_argument("--confidence", type=float, nargs="+", default=[0.0, 1.0, 2.0, 3.0])
    args = parser.parse_args()
    try:
        for name in (args.selection, args.evaluation, args.name):
            check_name(name)
    except ValueError as exc:
        parser.error(str(exc))
    selection = json.loads((RESULTS_DIR / args.selection).read_text())["checkpoints"]
    evaluation = {c["checkpoint"]: c for c in json.loads((RESULTS_DIR / args.evaluation).read_text())["checkpoints"]}
    on_selection = {c["checkpoint"]: c for c in selection}
    if set(evaluation) != set(on_selection):
        parser.error("the two sweeps hold different checkpoints")
    rows = []
    for z in args.confidence:
        name = replay(selection, z)
        ev = evaluation[name]
        rows.append({"confidence": z, "checkpoint": name,
                     "selection_vs_static_pct": on_selection[name]["vs_static_pct"],
                     "vs_static_pct": ev["vs_static_pct"], "vs_static_wins": ev["vs_static_wins"],
                     "vs_static_seeds": ev["vs_static_seeds"]})
        print(f"select_confidence {z:g}: {name}, {on_selection[name]['vs_static_pct']:+.3f} % on the selection "
              f"flights, {ev['vs_static_pct']:+.3f} % on the evaluation flights "
              f"(better on {ev['vs_static_wins']} of {ev['vs_static_seeds']})")
    out = {"selection": args.selection, "evaluation": args.evaluation, "replay": rows}
    print(f"wrote {write_json(args.name, out)}")


if __name__ == "__main__":
    main()
