"""`quadgen optimize-gains`: the command line of :func:`quadgen.tuning.optimize_gains.optimize_static_gains`."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from quadgen.analysis.motor_lag import tau_check
from quadgen.data.artefacts import static_set
from quadgen.io import jsonout
from quadgen.io.atomic import write_text
from quadgen.io.inputs import check_batch, positive_int, seed, seed_count
from quadgen.io.outputs import check_output_file
from quadgen.model import layout
from quadgen.model.params import load_params
from quadgen.sim.conditions.cli_options import add_params_option, add_plant_params_option, add_scenario_option
from quadgen.sim.conditions.gains_file import save_gains
from quadgen.sim.conditions.input_envelope import add_force_option, check_flight_inputs
from quadgen.sim.conditions.params_record import params_note, params_summary, params_toml
from quadgen.sim.conditions.plant_params import load_plant_params
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.conditions.user_inputs import flight_trajectory
from quadgen.tuning.optimize_all_gains import MISSIONS, optimize_all_gains
from quadgen.tuning.optimize_all_gains import UNITS as ALL_UNITS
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
    parser.add_argument("--all-gains", action="store_true",
                        help="move every gain of the controller (outer, inner, integral), each within x0.5-x2 of its "
                             "own, on the position error of the PX4 comparison's square and circle over --lags; writes "
                             "a parameter file (the controller with these gains) for --params of any command; use "
                             "--scenario sih_estimator, the plant that ranks controllers as SIH (docs/controller.md)")
    parser.add_argument("--lags", type=_lags, default=[0.05, 0.12], metavar="S,S",
                        help="with --all-gains: motor time constants the cost flies, comma separated (s; default "
                             "0.05,0.12)")
    parser.add_argument("--effort-tolerance", type=_fraction, default=0.25, metavar="F",
                        help="with --all-gains: the attitude error and the motor saturation may rise at most this "
                             "fraction above the controller's own (default 0.25; -1: no limit)")
    parser.add_argument("--json", action="store_true", help="print one JSON object (with a units map) at the end")
    args = parser.parse_args(argv)
    if args.all_gains:
        return _all_gains(parser, args)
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


def _fraction(text: str) -> float:
    """``--effort-tolerance``: a fraction >= 0, or -1 for no limit."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a number") from None
    if not (math.isfinite(v) and (v >= 0 or v == -1)):
        raise argparse.ArgumentTypeError(f"{text!r}: a fraction >= 0, or -1 for no limit")
    return v


def _lags(text: str) -> list[float]:
    """``--lags``: motor time constants in [0, 0.5] s, comma separated."""
    try:
        out = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: numbers, comma separated (e.g. 0.05,0.12)") from None
    if not out or not all(math.isfinite(t) and 0.0 <= t <= 0.5 for t in out):
        raise argparse.ArgumentTypeError(f"{text!r}: motor time constants in [0, 0.5] s")
    return out


def _all_gains(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """``--all-gains``: :func:`quadgen.tuning.optimize_all_gains.optimize_all_gains`, a parameter file out."""
    params = load_params(args.params)
    scen = get_scenario(args.scenario)
    if args.plant_params is not None:
        parser.error("--all-gains flies the controller's own vehicle: no --plant-params")
    if args.popsize < 2:
        parser.error("--popsize must be at least 2")
    check_flight_inputs(params, scen, args.scenario, None, force=args.force)
    n_seeds = args.seeds if args.seeds is not None else 3
    check_batch(args.popsize * n_seeds, int(round(flight_trajectory("paper", params, quiet=True).duration
                                                  / params.agent.period_s)), "--popsize x --seeds",
                "a smaller --popsize or fewer --seeds (one generation flies them all in one batch)")
    out = args.out or Path("out") / f"all_gains_{scen.name}.toml"
    check_output_file(out)
    at = max(args.lags)

    def margins_hold(gains: np.ndarray) -> bool:
        """6 dB / 45 deg on every loop at the largest lag (quadgen linearize), as the cascade was designed."""
        return tau_check("hover", params, gains, "margins")(at)[0]
    res = optimize_all_gains(params, args.scenario, [1000 + i for i in range(n_seeds)], args.lags, args.popsize,
                             args.max_iter, seed=args.seed, verbose=not args.json, feasible=margins_hold,
                             effort_tolerance=None if args.effort_tolerance == -1 else args.effort_tolerance)
    best = replace(params, gains=replace(params.gains, **res.gains))
    out.parent.mkdir(parents=True, exist_ok=True)
    head = (f"# every gain by quadgen optimize-gains --all-gains on '{args.scenario}' ({', '.join(MISSIONS)}, lags "
            f"{', '.join(f'{t:g}' for t in args.lags)} s, effort tolerance {res.effort_tolerance}): position cost "
            f"{res.cost_m:.4g} m ({res.change_pct:+.1f} % vs the controller's own)\n")
    write_text(out, head + params_toml(best).split("\n", 1)[1])
    if args.json:
        print(jsonout.dumps({**asdict(res), "file": str(out), "params": params_summary(params), "units": ALL_UNITS}))
    else:
        print(f"every gain on {args.scenario}: position cost {res.cost_m:.4f} m vs {res.start_cost_m:.4f} m with the "
              f"controller's own ({res.change_pct:+.1f} %), {res.evaluations} candidates in {res.wall_s:.0f} s")
        print(f"parameters written to {out}")
    return 0
