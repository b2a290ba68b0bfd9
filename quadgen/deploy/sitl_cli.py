"""`quadgen sitl`: parse the command line, pick the actor (the checkpoint's, the shipped default agent,
a fixed-seed random actor, or none) and fly :func:`quadgen.deploy.sitl.run_sitl`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from quadgen.deploy import actor_export as ax
from quadgen.deploy import sitl
from quadgen.deploy.export import ExportError, checkpoint_actor
from quadgen.io import jsonout
from quadgen.io.inputs import seed
from quadgen.model.params import ParamsError, load_params
from quadgen.rl.shipped import shipped_agent
from quadgen.sim.params_record import params_note
from quadgen.sim.plant_params import load_plant_params
from quadgen.sim.scenarios import get_scenario, scenario_names
from quadgen.sim.user_inputs import flight_trajectory


def sitl_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `quadgen sitl`; returns the exit status (2 for bad input)."""
    p = argparse.ArgumentParser(
        prog="quadgen sitl",
        description="Software in the loop: the compiled float flight C (controller + actor + autopilot) flies the "
                    "Python plant through the 45 s task; prints the RMSE of ||e_eta||, its maximum, the eq (26) "
                    "bins and the controller's status bits.")
    p.add_argument("checkpoint", nargs="?", type=Path, default=None,
                   help="quadgen.rl checkpoint (default: the agent shipped for the scenario, "
                        "quadgen/data/agent_<scenario>.pt, else quadgen/data/default_agent.pt)")
    p.add_argument("--scenario", default="nominal",
                   help=f"disturbance scenario: {', '.join(scenario_names())} "
                        "or a scenario TOML file (default: nominal)")
    p.add_argument("--seed", type=seed, default=0, help="disturbance seed of the vehicle (default: 0)")
    p.add_argument("--backend", default="c", choices=("c", "numpy"), help="plant backend (default: c)")
    p.add_argument("--params", type=Path, default=None, help="parameter TOML overriding the defaults")
    p.add_argument("--plant-params", type=Path, default=None, metavar="FILE",
                   help="plant-parameter TOML: the simulated vehicle differs from the model the autopilot is "
                        "generated for ([vehicle] mass, inertia, arm, Tmax, motor_tau_s over --params; [plant] "
                        "drag_xy, drag_z, motor_tau_s); docs/robustness.md")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--random-actor", action="store_true",
                     help="a fixed-seed random actor instead of a checkpoint (for checking the loop)")
    who.add_argument("--manual", action="store_true", help="actor off: the manual gains (n = 0)")
    p.add_argument("--trajectory", default="paper",
                   help="built-in trajectory name or a CSV of t, x, y, z, yaw (default: paper)")
    p.add_argument("--feedforward", action="store_true",
                   help="fly the trajectory's velocity and acceleration as feed-forward too, as PX4 streams "
                        "trajectory_setpoint (the paper's controller has none: off by default); "
                        "numerical derivatives, so "
                        "the trajectory should be smooth: a velocity jump is an acceleration spike")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        params = load_params(args.params)
        plant = load_plant_params(args.plant_params, params) if args.plant_params is not None else None
        note = params_note(params)
        if note:
            print(note, file=sys.stderr)
        kind = "paper"
        if args.random_actor or args.manual:
            arrays, source = ax.random_actor_arrays(0), "random actor (seed 0)"
        else:
            actor = checkpoint_actor(args.checkpoint if args.checkpoint is not None
                                     else shipped_agent(get_scenario(args.scenario)))
            arrays, source, kind = actor.arrays, actor.source, actor.observation

        trajectory = flight_trajectory(args.trajectory, params)
        result = sitl.run_sitl(arrays, params, scenario=args.scenario, seed=args.seed, backend=args.backend,
                          actor_enabled=not args.manual, trajectory=trajectory, feedforward=args.feedforward,
                          plant=plant, observation=kind)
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
        print(f"quadgen sitl: {source}, scenario {result.scenario}, {result.err_norm.size} agent steps "
              f"({result.wall_s:.1f} s)")
        print(f"  RMSE ||e_eta|| = {result.rmse:.6e} rad, max {result.max_err:.4g} rad")
        print(f"  bins {result.bin_counts} -> reward {result.reward:g}")
        if result.status_counts:
            print("  status (controller steps): " + ", ".join(f"{k} {v}" for k, v in result.status_counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(sitl_main())
