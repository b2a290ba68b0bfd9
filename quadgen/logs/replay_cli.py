"""`quadgen replay FILE.ulg [CHECKPOINT | --gains G] [--params P] [--scenario S] [--out DIR] [--force] [--json]`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quadgen.io.inputs import seed
from quadgen.io.jsonout import dumps
from quadgen.io.outputs import check_output_dir
from quadgen.logs import integrity
from quadgen.logs.errors import LogError
from quadgen.logs.reader import open_log
from quadgen.logs.replay import replay, write_replay_outputs
from quadgen.logs.segments import Window, add_window_args
from quadgen.model.params import load_params
from quadgen.rl.checkpoint import load_actor
from quadgen.rl.evaluate import actor_policy
from quadgen.sim.conditions.cli_options import add_params_option, add_scenario_option
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.input_envelope import add_force_option, check_flight_inputs
from quadgen.sim.conditions.scenarios import get_scenario

__all__ = ["replay_main"]


def _fmt(v: Any, scale: float = 1.0, digits: str = ".3f") -> str:
    return "n/a" if v is None else format(v * scale, digits)


def _text(report: dict[str, Any], controller: str) -> str:
    lg, sm = report["log"], report["simulation"]
    seg = report["segment"]
    lines = [f"quadgen replay: {report['log_file']}, flight {seg['start_s']:.1f}-{seg['end_s']:.1f} s "
             f"({report['steps']} airborne agent steps), simulated with {controller}, scenario {report['scenario']}",
             f"  {'':22s} {'log (PX4)':>12s} {'simulation':>12s}"]
    rows = [("RMSE ||e_eta|| (e-3 rad)", "rmse", 1e3), ("max ||e_eta|| (rad)", "max_err", 1.0),
            ("position RMSE (m)", "position_rmse_m", 1.0), ("position max (m)", "position_max_m", 1.0),
            ("reward (eq 26)", "reward_sum", 1.0)]
    for label, key, scale in rows:
        lines.append(f"  {label:24s} {_fmt(lg.get(key), scale):>10s} {_fmt(sm.get(key), scale):>12s}")
    lines.append(f"  bin counts log {lg.get('bin_counts')}, simulation {sm.get('bin_counts')}")
    lines += [f"  warning: {w}" for w in report["warnings"]]
    for f in report.get("files", []):
        lines.append(f"  wrote {f}")
    return "\n".join(lines)


def replay_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen replay`; inputs and outputs are checked before the flight."""
    parser = argparse.ArgumentParser(prog="quadgen replay",
                                     description="Fly a ULog's reference through quadgen's simulator.")
    parser.add_argument("file", type=Path, help="the flight log (.ulg)")
    parser.add_argument("checkpoint", nargs="?", type=Path, help="an agent checkpoint to fly (else fixed --gains)")
    parser.add_argument("--gains", default=None, help="manual (default), or a TOML file with a [gains] table")
    add_params_option(parser, note="the simulated vehicle, e.g. from quadgen identify")
    add_scenario_option(parser, note="the simulation's")
    add_window_args(parser)
    add_force_option(parser, also="analyse a corrupt or truncated log (what could be read, under a warning) "
                                  "instead of refusing it")
    parser.add_argument("--out", type=Path, help="folder for replay_error_norm.png and replay_position.png")
    parser.add_argument("--seed", type=seed, default=0, help="disturbance seed of the simulated flight (default 0)")
    parser.add_argument("--backend", default="c", choices=["c", "numpy", "casadi"],
                        help="simulator backend (default c)")
    parser.add_argument("--json", action="store_true", help="print one strict JSON object instead of a table")
    args = parser.parse_args(argv)
    if args.checkpoint is not None and args.gains is not None:
        raise LogError("give either a CHECKPOINT or --gains, not both")
    params = load_params(args.params)
    scenario = get_scenario(args.scenario)
    window = Window(args.t_from, args.t_to)
    policy, gains, controller = None, None, f"{args.gains or 'manual'} gains"
    if args.checkpoint is not None:
        policy, controller = actor_policy(load_actor(args.checkpoint)), f"the agent {args.checkpoint}"
    else:
        gains = load_gains(args.gains or "manual", params)
    check_flight_inputs(params, scenario, args.scenario, None, None if gains is None or args.gains in (None, "manual")
                        else gains, str(args.gains), force=args.force)
    if args.out is not None:
        check_output_dir(args.out)
    log = open_log(args.file)
    integrity.check(log, args.force)
    with integrity.explain(log):
        report, arrays = replay(log, window, params, args.scenario, gains=gains, policy=policy,
                                backend=args.backend, seed=args.seed)
    report["controller"] = controller
    if args.out is not None:
        report["files"] = [str(p) for p in write_replay_outputs(args.out, report, arrays)]
    report["units"] = {"rmse": "rad", "max_err": "rad", "mean_err": "rad", "position_rmse_m": "m",
                       "position_max_m": "m", "reward_sum": "1 (eq 26)", "start_s": "s", "end_s": "s"}
    print(dumps(report) if args.json else _text(report, controller))
    return 0


if __name__ == "__main__":
    sys.exit(replay_main(sys.argv[1:]))
