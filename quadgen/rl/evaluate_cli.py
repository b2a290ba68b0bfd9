"""`quadgen evaluate`: the paper's table (section 5.2-5.3) and figures 6-7, plus the static baseline,
for the agent as deployed (through its run-time guard, docs/guard.md).

Exit status: 0, 2 for bad input (an input beyond the plausible envelope included, docs/plausibility.md,
unless ``--force``; more than :data:`quadgen.io.inputs.MAX_SEEDS` seeds), and
:data:`quadgen.sim.engine.divergence.EXIT_DIVERGED` (3) when any flight diverged (the table and the figures
are written; the diverged settings' numbers are null)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from quadgen.data.artefacts import DEFAULT_AGENT, shown, static_set
from quadgen.deploy.envelope import guard_arrays
from quadgen.io import jsonout
from quadgen.io.atomic import write_text
from quadgen.io.inputs import check_batch, seed, seed_count
from quadgen.io.outputs import check_output_dir
from quadgen.model import layout
from quadgen.model.params import load_params
from quadgen.rl.checkpoint import load_actor
from quadgen.rl.evaluate import evaluate, format_table
from quadgen.rl.evaluate_figures import write_figures
from quadgen.rl.shipped import shipped_agent, shipped_static
from quadgen.sim.conditions.cli_options import (
    add_params_option,
    add_plant_params_option,
    add_scenario_option,
    add_trajectory_option,
)
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.input_envelope import check_flight_inputs
from quadgen.sim.conditions.params_record import params_note, params_summary, params_toml
from quadgen.sim.conditions.plant_params import load_plant_params, plant_toml
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.conditions.user_inputs import flight_trajectory
from quadgen.sim.engine.divergence import EXIT_DIVERGED

__all__ = ["evaluate_main"]


def evaluate_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen evaluate`."""
    parser = argparse.ArgumentParser(
        prog="quadgen evaluate",
        description="The paper's table (RMSE of ||e_eta||: manual gains, static optimum, RL fine-tuned) and "
                    "figures 6-7: every gain setting flies the same scenario with the same seeds.")
    parser.add_argument("checkpoint", nargs="?", type=Path,
                        help=f"a quadgen train checkpoint (default: the one shipped agent, {shown(DEFAULT_AGENT)}, "
                             "whatever the scenario)")
    add_scenario_option(parser)
    add_trajectory_option(parser)
    parser.add_argument("--seed", type=seed, default=0, help="first disturbance seed (default 0)")
    parser.add_argument("--seeds", type=seed_count, default=1, metavar="K",
                        help="number of seeded flights averaged, seeds SEED to SEED+K-1 (default 1, at most 1000)")
    parser.add_argument("--static", default="auto",
                        help=f"static gains TOML to compare, 'auto' ({shown(static_set('<scenario>'))} where "
                             "shipped; default) or 'none'")
    add_params_option(parser)
    add_plant_params_option(parser)
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="folder for fig6_error_norm.png, fig7_gains.png and params_used.toml")
    parser.add_argument("--no-guard", action="store_true",
                        help="fly the raw policy, without the deployed agent's run-time guard (docs/guard.md)")
    parser.add_argument("--force", action="store_true",
                        help="fly inputs beyond the plausible envelope (docs/plausibility.md: wind, motor lag, mass "
                             "and inertia ratios, rates, static gains outside the optimiser's box), noting each")
    parser.add_argument("--json", action="store_true", help="print one JSON object (with a units map) instead")
    args = parser.parse_args(argv)
    # Every input, then the outputs, before any flight.
    params = load_params(args.params)
    scen = get_scenario(args.scenario)  # a name or a scenario file; its name picks the shipped agent
    plant = load_plant_params(args.plant_params, params) if args.plant_params is not None else None
    trajectory = flight_trajectory(args.trajectory, params)
    check_batch(args.seeds, int(round(trajectory.duration / params.agent.period_s)))
    ckpt = args.checkpoint if args.checkpoint is not None else shipped_agent(scen)
    load_actor(ckpt, obs_dim=layout.N_OBS, act_dim=layout.N_TUNED)
    static_gains = None
    if args.static == "auto":
        static = shipped_static(scen)
        if static is not None and params.gains != load_params().gains:
            # The shipped static optima were searched in the box of the paper's manual gains: not this controller's.
            print(f"note: {static.name} is the optimum around the paper's manual gains, not those of {params.source}: "
                  "no static comparison (--static FILE gives one)", file=sys.stderr)
            static = None
    elif args.static == "none":
        static = None
    else:
        static = Path(args.static)
    if static is not None:
        static_gains = load_gains(static, params)
    check_flight_inputs(params, scen, args.scenario, plant, static_gains, str(static), force=args.force)
    if args.out is not None:
        check_output_dir(args.out)
    note = params_note(params)
    if note:
        print(note, file=sys.stderr)
    res = evaluate(ckpt, args.scenario, args.trajectory, range(args.seed, args.seed + args.seeds), static, params,
                   plant=plant, guard=None if args.no_guard else guard_arrays(ckpt))
    files = []
    if args.out:
        files = write_figures(args.out, res)
        files.append(write_text(args.out / "params_used.toml", params_toml(params)))
        if plant is not None:
            files.append(write_text(args.out / "plant_params_used.toml", plant_toml(plant)))
    public = {k: v for k, v in res.items() if not k.startswith("_")}
    public["params"] = params_summary(params)
    if files:
        public["files"] = [str(p) for p in files]
    if args.json:
        print(jsonout.dumps(public))
    else:
        print(format_table(res))
        if files:
            print(f"  written to {args.out}/: {', '.join(p.name for p in files)}")
    if res["_diverged_lines"]:
        for line in res["_diverged_lines"].values():
            print(f"quadgen evaluate: {line}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0


if __name__ == "__main__":
    sys.exit(evaluate_main(sys.argv[1:]))
