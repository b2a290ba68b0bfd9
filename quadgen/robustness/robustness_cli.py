"""`quadgen robustness [CHECKPOINT | GAINS.toml]`: the robustness matrix of an agent (or a gains file).

Conditions x trajectories x vehicle mismatch, manual gains, a static gain set and the candidate on the
same paired seeds per cell; writes ``DIR/robustness.json`` after every group (marked partial until the
last, :mod:`quadgen.robustness.progress`; ``--resume`` flies only what it lacks), then
``DIR/robustness.png`` (a heat map), and prints the summary.  Definitions: docs/robustness.md.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quadgen.data.artefacts import DEFAULT_AGENT, shown, static_set
from quadgen.io import jsonout
from quadgen.io.cli_options import add_params_option
from quadgen.io.inputs import InputError, check_batch, seed, seed_count
from quadgen.io.outputs import check_output_dir
from quadgen.model.params import load_params
from quadgen.rl.shipped import shipped_static
from quadgen.robustness.matrix import (
    CONDITIONS,
    FULL,
    MATRIX_STATIC,
    MISMATCHES,
    QUICK,
    SEED_BASE,
    SEEDS_PER_CELL,
    TRAJECTORIES,
    matrix_seeds,
)
from quadgen.robustness.progress import RECORD, load_resumable, record, run_config, write_record
from quadgen.robustness.report import heatmap
from quadgen.robustness.runner import GroupResult, load_candidate, run_matrix
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.input_envelope import add_force_option, check_flight_inputs, check_gains, check_scenario
from quadgen.sim.conditions.params_record import params_note
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.conditions.user_inputs import flight_trajectory
from quadgen.sim.engine.divergence import EXIT_DIVERGED

__all__ = ["robustness_main"]


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("give at least one name (comma-separated)")
    return names


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="quadgen robustness",
        description="The robustness matrix: conditions x trajectories x vehicle mismatch; in every cell manual "
                    "gains, a static gain set and the candidate (an agent checkpoint through its run-time guard, as "
                    "deployed, or a gains file) fly the same seeds; per cell the mean RMSE of ||e_eta|| and the "
                    "paired change of the candidate vs manual and vs static (standard error, wins). Writes "
                    "DIR/robustness.json after every group (marked partial until the last; --resume continues it) "
                    "and, at the end, the heat map DIR/robustness.png.")
    p.add_argument("candidate", nargs="?", type=Path, default=None,
                   help="a quadgen train checkpoint, or a gains TOML (flown as fixed gains); default: the shipped "
                        f"default agent {shown(DEFAULT_AGENT)}")
    p.add_argument("--static", type=Path, default=None, metavar="FILE",
                   help=f"the static gain set compared (default {shown(static_set(MATRIX_STATIC))}: the best single "
                        "static set for the whole matrix, bench/static_matrix.py)")
    p.add_argument("--conditions", type=_names, default=None, metavar="A,B",
                   help=f"scenario names or files (default: {', '.join(CONDITIONS)})")
    p.add_argument("--trajectories", type=_names, default=None, metavar="A,B",
                   help=f"trajectory names or CSV files (default: {', '.join(TRAJECTORIES)})")
    p.add_argument("--mismatches", type=_names, default=None, metavar="A,B",
                   help=f"vehicle mismatches (default: {', '.join(MISMATCHES)})")
    p.add_argument("--seeds", type=seed_count, default=None, metavar="K",
                   help=f"paired seeds per cell (default {SEEDS_PER_CELL})")
    p.add_argument("--first-seed", type=seed, default=SEED_BASE, metavar="N",
                   help=f"first seed (default {SEED_BASE}: disjoint from the training, selection and "
                        "optimize-gains seeds, docs/robustness.md)")
    p.add_argument("--quick", action="store_true",
                   help="a reduced matrix (nominal and motor_lag50, the paper's task, no mismatch and mass +20 %%, "
                        "2 seeds) unless the options above say otherwise")
    p.add_argument("--no-guard", action="store_true",
                   help="fly the agent's raw policy, without its run-time guard")
    add_params_option(p)
    p.add_argument("--out", type=Path, default=Path("out") / "robustness", metavar="DIR",
                   help="folder for robustness.json and robustness.png (default out/robustness)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run recorded in DIR/robustness.json (after a Ctrl-C or a crash): fly only the "
                        "groups it lacks; refused when its candidate, static set, parameters, conditions, "
                        "trajectories, mismatches or seeds differ from this run's")
    add_force_option(p)
    p.add_argument("--json", action="store_true", help="print the JSON instead of the summary")
    return p


def robustness_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen robustness`: every input and the outputs checked before any flight."""
    args = _parser().parse_args(argv)
    params = load_params(args.params)
    base = QUICK if args.quick else FULL
    count = args.seeds if args.seeds is not None else len(base.seeds)
    try:
        matrix = base.subset(args.conditions, args.trajectories, args.mismatches,
                             matrix_seeds(count, args.first_seed))
    except ValueError as exc:
        raise InputError(str(exc)) from None
    scenarios = {c: get_scenario(c) for c in matrix.conditions}
    names = {c: s.name for c, s in scenarios.items()}
    # every cell flies each gain setting as one batch: all mismatches x seeds
    for t in matrix.trajectories:
        steps = int(round(flight_trajectory(t, params, quiet=True).duration / params.agent.period_s))
        check_batch(len(matrix.mismatches) * count, steps, "--seeds x --mismatches",
                    "fewer --seeds or --mismatches (each trajectory flies them all in one batch)")
    candidate = load_candidate(args.candidate, params, guard=not args.no_guard)
    static_path = args.static if args.static is not None else shipped_static(MATRIX_STATIC)
    static = load_gains(static_path, params)
    first, *others = matrix.conditions
    check_flight_inputs(params, scenarios[first], first, None, candidate.gains, str(candidate.path), force=args.force)
    for c in others:
        check_scenario(params, scenarios[c], c, force=args.force)
    if args.static is not None:  # the shipped set is checked by tests/test_plausibility.py, for the paper's controller
        check_gains(params, static, str(static_path), force=args.force)
    check_output_dir(args.out)
    config = run_config(matrix, candidate, static_path, static, params)
    json_path = args.out / RECORD
    done, earlier_s = load_resumable(json_path, config) if args.resume else ({}, 0.0)
    note = params_note(params)
    if note:
        print(note, file=sys.stderr)
    if count < SEEDS_PER_CELL and not args.quick:
        print(f"note: {count} seeds per cell, fewer than the matrix's {SEEDS_PER_CELL}", file=sys.stderr)
    resumed = f"; {len(done) * len(matrix.mismatches)} cells from {json_path}" if done else ""
    print(f"quadgen robustness: {candidate.name} on {matrix.cells} cells ({len(matrix.conditions)} conditions x "
          f"{len(matrix.trajectories)} trajectories x {len(matrix.mismatches)} mismatches), {count} seeds each"
          f"{resumed}", file=sys.stderr)
    t0 = time.perf_counter()
    saved: dict[str, Any] = {}

    def save(groups: list[GroupResult]) -> dict[str, Any]:
        saved.update(record(groups, matrix, candidate, Path(static_path).name, earlier_s + time.perf_counter() - t0,
                            names, config))
        write_record(json_path, saved)
        return saved

    args.out.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(FileNotFoundError):  # the heat map comes at the end: none of another run meanwhile
        (args.out / "robustness.png").unlink()
    finished = [done[k] for k in ((c, t) for c in matrix.conditions for t in matrix.trajectories) if k in done]
    save(finished)  # before the first flight: the folder shows this run (partial), not the previous one
    try:
        groups = run_matrix(params, matrix, candidate, static, done=done, on_group=save,
                            progress=lambda line: print(f"  {line}", file=sys.stderr))
    except KeyboardInterrupt:
        print(f"quadgen robustness: {saved['cells_done']} of {matrix.cells} cells kept in {json_path} (marked "
              "partial); --resume with the same options flies the rest", file=sys.stderr)
        raise
    result = save(groups)
    png_path = heatmap(result, args.out / "robustness.png")
    lost = result["summary"]["diverged_cells"]
    if args.json:
        print(jsonout.dumps({**result, "files": [str(json_path), str(png_path)]}))
        return EXIT_DIVERGED if lost else 0
    s = result["summary"]
    print(f"{candidate.name} vs manual over {s['cells']} cells: mean paired change "
          f"{s['mean_agent_vs_manual_pct']:+.1f} %, worse than manual (mean > +1 % or > 2 standard errors) in "
          f"{s['worse_than_manual']}, better (by > 2 standard errors) in {s['better_than_manual']}; vs "
          f"{result['static']}: {s['mean_agent_vs_static_pct']:+.1f} %, worse in {s['worse_than_static']}")
    w = s["worst_cell"]
    print(f"  worst cell: {w['condition']} x {w['trajectory']} x {w['mismatch']}: {w['agent_vs_manual_pct']:+.1f} %")
    print(f"  {'condition':14s} {'trajectory':15s} {'mismatch':16s} {'manual':>9s} {'static':>9s} {'agent':>9s} "
          f"{'vs manual':>17s} {'vs static':>17s} wins")
    for c in result["cells"]:
        print(f"  {c['condition']:14s} {c['trajectory']:15s} {c['mismatch']:16s} {c['manual_rmse']:9.4g} "
              f"{c['static_rmse']:9.4g} {c['agent_rmse']:9.4g} "
              f"{c['agent_vs_manual_pct']:+8.1f} +- {c['agent_vs_manual_sem_pct'] or 0:5.1f} "
              f"{c['agent_vs_static_pct']:+8.1f} +- {c['agent_vs_static_sem_pct'] or 0:5.1f} "
              f"{c['agent_wins_vs_manual']}/{c['seeds']}"
              + ("  DIVERGED (manual/static/agent flights: {manual}/{static}/{agent})".format(**c["diverged"])
                 if any(c["diverged"].values()) else ""))
    print(f"  {result['wall_s']:.0f} s; {json_path}, {png_path}")
    if lost:
        print(f"quadgen robustness: flights diverged in {lost} of {s['cells']} cells (marked DIVERGED; their RMSE "
              "is null)", file=sys.stderr)
        return EXIT_DIVERGED
    return 0


if __name__ == "__main__":
    sys.exit(robustness_main(sys.argv[1:]))
