"""`quadgen sitl`: parse the command line, pick the actor (the checkpoint's, the shipped default agent,
a fixed-seed random actor, or none) and fly :func:`quadgen.deploy.sitl.run_sitl`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from quadgen.data.artefacts import DEFAULT_AGENT, shown
from quadgen.deploy import actor_export as ax
from quadgen.deploy import sitl
from quadgen.deploy.autopilot_export import STATUS_AGENT_STEP, STATUS_NAMES
from quadgen.deploy.export import ExportError, checkpoint_actor
from quadgen.deploy.sitl_setpoints import FEEDFORWARD
from quadgen.io import jsonout
from quadgen.io.inputs import nonneg_float, seed
from quadgen.model.params import ParamsError, load_params
from quadgen.rl.shipped import shipped_agent
from quadgen.sim.conditions.cli_options import (
    add_params_option,
    add_plant_params_option,
    add_scenario_option,
    add_trajectory_option,
)
from quadgen.sim.conditions.input_envelope import add_force_option, check_flight_inputs
from quadgen.sim.conditions.params_record import params_note
from quadgen.sim.conditions.plant_params import load_plant_params
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.conditions.user_inputs import flight_trajectory


def sitl_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `quadgen sitl`; returns the exit status (2 for bad input)."""
    p = argparse.ArgumentParser(
        prog="quadgen sitl",
        description="Software in the loop: the compiled float flight C (controller + actor + autopilot) flies the "
                    "Python plant through the 45 s task, its reference the PX4 module's (the trajectory as Offboard "
                    "setpoints through the module's flight-mode unit); prints the RMSE of ||e_eta||, its maximum, "
                    "the eq (26) bins and the controller's status bits.")
    p.add_argument("checkpoint", nargs="?", type=Path, default=None,
                   help=f"quadgen.rl checkpoint (default: the one shipped agent, {shown(DEFAULT_AGENT)}, "
                        "whatever the scenario)")
    add_scenario_option(p)
    p.add_argument("--seed", type=seed, default=0, help="disturbance seed of the vehicle (default: 0)")
    p.add_argument("--backend", default="c", choices=("c", "numpy"), help="plant backend (default: c)")
    add_params_option(p)
    add_plant_params_option(p)
    who = p.add_mutually_exclusive_group()
    who.add_argument("--random-actor", action="store_true",
                     help="a fixed-seed random actor instead of a checkpoint (for checking the loop)")
    who.add_argument("--manual", action="store_true", help="actor off: the manual gains (n = 0)")
    add_trajectory_option(p)
    p.add_argument("--feedforward", nargs="?", const="full", default="none", choices=FEEDFORWARD,
                   help="what the trajectory_setpoint stream carries besides position and yaw, as the PX4 harness "
                        "streams it: full (velocity and acceleration; the default of the option alone), velocity, "
                        "or none (the paper's reference; default). The paper and helix tasks' derivatives are "
                        "analytic (as the harness's); a CSV's are numerical, so it should be smooth: a velocity "
                        "jump is an acceleration spike")
    p.add_argument("--stream-hz", type=nonneg_float, default=None, metavar="HZ",
                   help="setpoint rate (the PX4 harness streams 60 Hz); the controller flies the latest one "
                        "(default: a fresh setpoint every controller step)")
    add_force_option(p)
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        params = load_params(args.params)
        plant = load_plant_params(args.plant_params, params) if args.plant_params is not None else None
        scenario = get_scenario(args.scenario)
        check_flight_inputs(params, scenario, args.scenario, plant, force=args.force)
        note = params_note(params)
        if note:
            print(note, file=sys.stderr)
        kind = "paper"
        if args.random_actor or args.manual:
            arrays, source = ax.random_actor_arrays(0), "random actor (seed 0)"
        else:
            actor = checkpoint_actor(args.checkpoint if args.checkpoint is not None
                                     else shipped_agent(scenario))
            arrays, source, kind = actor.arrays, actor.source, actor.observation

        trajectory = flight_trajectory(args.trajectory, params)
        result = sitl.run_sitl(arrays, params, scenario=args.scenario, seed=args.seed, backend=args.backend,
                               actor_enabled=not args.manual, trajectory=trajectory, feedforward=args.feedforward,
                               plant=plant, observation=kind, stream_hz=args.stream_hz)
    except (ExportError, ParamsError, ValueError) as exc:
        print(f"quadgen sitl: error: {exc}", file=sys.stderr)
        return 2
    if args.manual:
        source = "manual gains (actor off)"
    if args.json:
        print(jsonout.dumps({**result.to_json(), "actor": source,
                             "units": {"rmse": "rad", "max_err": "rad", "reward": "eq 26 reward units",
                                       "bin_counts": "agent steps", "n_steps": "agent steps",
                                       "status_counts": "controller steps", "wall_s": "s"}}))
    else:
        print(f"quadgen sitl: the compiled C autopilot (actor: {source}) flew the Python plant, scenario "
              f"{result.scenario}, seed {args.seed}, {result.err_norm.size} agent steps ({result.wall_s:.1f} s)")
        print(f"  RMSE ||e_eta|| = {result.rmse:.6e} rad, max {result.max_err:.4g} rad")
        print(f"  bins {result.bin_counts} -> reward {result.reward:g}")
        agent_steps = result.status_counts.get(STATUS_NAMES[STATUS_AGENT_STEP], 0)
        bits = {k: v for k, v in result.status_counts.items() if k != STATUS_NAMES[STATUS_AGENT_STEP]}
        steps = result.err_norm.size * params.steps_per_agent
        actor = ("the actor was off (--manual)" if args.manual
                 else f"the actor ran at {agent_steps} agent steps")
        print(f"  {actor}; " + (f"controller steps (of {steps}) with a status bit: " +
                                ", ".join(f"{k} {v}" for k, v in bits.items()) if bits
                                else f"no fault or limit bit in its {steps} controller steps") +
              " (the bits: generated/c/quadgen_autopilot.h)")
        events = {k: v for k, v in result.mode_events.items() if v}
        if events:
            print("  flight-mode unit: " + ", ".join(f"{k} {v}" for k, v in events.items()))
    return 0


if __name__ == "__main__":
    sys.exit(sitl_main())
