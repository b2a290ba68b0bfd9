"""`quadgen optimize-gains`: the command line of :func:`quadgen.tuning.optimize_gains.optimize_static_gains`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from quadgen.data.artefacts import static_set
from quadgen.io import jsonout
from quadgen.io.inputs import check_batch, positive_int, seed, seed_count
from quadgen.io.outputs import check_output_file
from quadgen.model import layout
from quadgen.model.params import load_params
from quadgen.sim.conditions.cli_options import add_params_option, add_plant_params_option, add_scenario_option
from quadgen.sim.conditions.gains_file import save_gains
from quadgen.sim.conditions.input_envelope import add_force_option, check_flight_inputs
from quadgen.sim.conditions.params_record import params_note, params_summary
from quadgen.sim.conditions.plant_params import load_plant_params
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.conditions.user_inputs import flight_trajectory
from quadgen.tuning.optimize_gains import UNITS, optimize_static_gains

__all__ = ["optimize_gains_main"]


def optimize_gains_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen optimize-gains`."""
    parser = argparse.ArgumentParser(
        prog="quadgen optimize-gains",
        description="Best static inner-loop gains in the agent's +-a box (eq 22 with a constant action), by "
                    "CMA-ES on the mean RMSE of ||e_eta|| over seeded flights; writes a gains TOML.")
    add_scenario_option(parser)
    parser.add_argument("--seeds", type=seed_count, default=None, metavar="K",
                        help="flights per candidate, seeds 1000 to 999+K (default 1 on nominal, 4 otherwise)")
    parser.add_argument("--popsize", type=positive_int, default=10, metavar="N",
                        help="CMA-ES population: candidates per generation (at least 2, default 10)")
    parser.add_argument("--max-iter", type=positive_int, default=25, metavar="G",
                        help="most CMA-ES generations (default 25; it may stop earlier when converged)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the CMA-ES sampler (default 0)")
    add_params_option(parser)
    add_plant_params_option(parser)
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help=f"gains TOML to write (default out/{static_set('<scenario>')})")
    add_force_option(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object (with a units map) at the end")
    args = parser.parse_args(argv)
    params = load_params(args.params)
    scen = get_scenario(args.scenario)
    plant = load_plant_params(args.plant_params, params) if args.plant_params is not None else None
    check_flight_inputs(params, scen, args.scenario, plant, force=args.force)
    if args.popsize < 2:
        parser.error("--popsize must be at least 2")
    n_seeds = args.seeds if args.seeds is not None else (1 if scen.is_nominal else 4)
    # one generation is one batch of popsize x seeds vehicles on the paper's task
    check_batch(args.popsize * n_seeds, int(round(flight_trajectory("paper", params, quiet=True).duration
                                                  / params.agent.period_s)), "--popsize x --seeds",
                "a smaller --popsize or fewer --seeds (one generation flies them all in one batch)")
    seeds = [1000 + i for i in range(n_seeds)]
    out = args.out or Path("out") / static_set(scen.name)
    check_output_file(out)  # before the search, not after it
    note = params_note(params)
    if note:
        print(note, file=sys.stderr)
    res = optimize_static_gains(params, args.scenario, seeds, args.popsize, args.max_iter, seed=args.seed,
                                verbose=not args.json, plant=plant)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_gains(out, np.array([res.gains[n] for n in layout.GAINS]),
               comment=f"static-optimal gains on '{args.scenario}' by quadgen optimize-gains: RMSE "
                       f"{res.rmse:.6g} rad ({res.change_pct:+.1f} % vs manual), action {res.action}")
    if args.json:
        extra = {"plant_params": plant.source} if plant is not None else {}
        print(jsonout.dumps({**asdict(res), "file": str(out), "params": params_summary(params), **extra,
                             "units": UNITS}))
    else:
        print(f"static optimum on {args.scenario}: RMSE {res.rmse * 1e3:.3f} e-3 rad vs manual "
              f"{res.manual_rmse * 1e3:.3f} e-3 ({res.change_pct:+.1f} %), n = "
              f"[{', '.join(f'{v:+.3f}' for v in res.action)}], {res.evaluations} flights in {res.wall_s:.0f} s")
        print(f"gains written to {out}")
    return 0
