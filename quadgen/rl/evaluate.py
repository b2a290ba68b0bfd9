"""`quadgen evaluate`: the paper's table (section 5.2-5.3) and figures 6-7, plus the static baseline.

Manual gains, the static-optimal gains (when a gains file is given or shipped for the scenario) and the
tuned gains of the agent fly the same scenario with the same seeds; the RMSE of ||e_eta|| (true
attitude) over the flight is compared.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from quadgen.model import layout
from quadgen.rl.shipped import shipped, shipped_agent, shipped_static

__all__ = ["actor_policy", "evaluate", "evaluate_main", "format_table", "paired_change", "shipped",
           "shipped_agent", "shipped_static", "write_figures"]

#: Units of the keys of the JSON report (every RMSE is of ||e_eta||).
UNITS = {"manual_rmse": "rad", "static_rmse": "rad", "tuned_rmse": "rad", "per_seed_rmse": "rad",
         "change_pct": "%", "static_change_pct": "%", "tuned_vs_static_pct": "%", "tuned_vs_static_mean_pct": "%",
         "tuned_vs_static_sem_pct": "%", "tuned_vs_static_wins": "seeds", "tuned_vs_static_seeds": "seeds"}


def actor_policy(actor: torch.nn.Module):
    """Observations (N, 12) -> actions (N, 5), the float32 torch actor."""

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        return actor(torch.as_tensor(np.asarray(obs, dtype=np.float32))).numpy().astype(float)

    return policy


def _change_pct(value: float, reference: float) -> float:
    """Relative change in % (0 when both are 0: a flight with no attitude error at all)."""
    if reference == 0.0:
        return 0.0 if value == 0.0 else float("inf")
    return (value / reference - 1.0) * 100.0


def paired_change(values: np.ndarray, reference: np.ndarray, prefix: str) -> dict:
    """Per-seed change of ``values`` vs ``reference`` (same seeds) in %: mean, its standard error, wins.

    The flights share their disturbances seed by seed, so the paired spread is what says whether a
    difference of a fraction of a percent is more than the luck of the seeds.
    """
    ok = reference > 0
    d = (values[ok] / reference[ok] - 1.0) * 100.0
    sem = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    return {f"{prefix}_mean_pct": float(d.mean()) if d.size else float("nan"), f"{prefix}_sem_pct": sem,
            f"{prefix}_wins": int((d < 0).sum()), f"{prefix}_seeds": int(d.size)}


def evaluate(checkpoint: Path, scenario: str = "nominal", trajectory: str = "paper", seeds: Sequence[int] = (0,),
             static_gains: Path | None = None, params=None, backend: str = "c", plant=None,
             guard: bool = True) -> dict:
    """Fly manual, static (optional) and tuned on the same seeds; metrics averaged over the seeds
    (``plant``: a :class:`quadgen.sim.plant_params.PlantSpec` of a simulated vehicle that differs from
    the controller's model).  The tuned flight goes through the deployed agent's run-time guard
    (docs/guard.md) as the C autopilot flies it, unless ``guard`` is false (the raw policy).

    The checkpoint's actor and the static gains are read and checked (an actor for another
    observation vector is a CheckpointError) before anything flies."""
    from quadgen.analysis.metrics import rmse
    from quadgen.model.params import load_params
    from quadgen.rl.checkpoint import load_actor
    from quadgen.sim.env import make_flight
    from quadgen.sim.gains_file import load_gains
    from quadgen.sim.runner import fly
    from quadgen.sim.user_inputs import is_paper_task

    params = params or load_params()
    seeds = list(seeds)
    actor = load_actor(checkpoint, obs_dim=layout.N_OBS, act_dim=layout.N_TUNED)
    static = load_gains(static_gains, params) if static_gains is not None else None
    flight = make_flight(params, scenario, trajectory, len(seeds), backend, plant=plant)
    logs = {"manual": fly(flight, seeds, gains=params.gains.to_vector())}
    if static is not None:
        logs["static"] = fly(flight, seeds, gains=static)
    from quadgen.deploy.envelope import guard_arrays

    logs["tuned"] = fly(flight, seeds, policy=actor_policy(actor), guard=guard_arrays(checkpoint) if guard else None)
    out: dict = {"scenario": getattr(scenario, "name", scenario), "trajectory": str(trajectory), "seeds": seeds,
                 "checkpoint": str(checkpoint),
                 "paper_task": is_paper_task(scenario, trajectory, params) and (plant is None
                                                                                or not plant.differs_from(params))}
    if plant is not None:
        out["plant_params"] = plant.source
    out["guard"] = bool(guard)
    if guard:
        out["guard_engaged_share"] = float(np.mean(logs["tuned"].meta["guard_weight"] < 1.0 - 1e-3))
    per_seed = {name: np.asarray(rmse(log.agent_err.T), dtype=float) for name, log in logs.items()}
    for name, values in per_seed.items():
        out[f"{name}_rmse"] = float(np.mean(values))
    out["per_seed_rmse"] = {name: values.tolist() for name, values in per_seed.items()}
    out["change_pct"] = _change_pct(out["tuned_rmse"], out["manual_rmse"])
    if "static_rmse" in out:
        out["static_change_pct"] = _change_pct(out["static_rmse"], out["manual_rmse"])
        out["static_gains"] = str(static_gains)
        out["tuned_vs_static_pct"] = _change_pct(out["tuned_rmse"], out["static_rmse"])
        out.update(paired_change(per_seed["tuned"], per_seed["static"], "tuned_vs_static"))
    out["units"] = {k: v for k, v in UNITS.items() if k in out}
    out["_logs"] = logs
    out["_manual_tuned"] = params.gains.tuned()
    out["_corners"] = getattr(flight.trajectory, "corner_times", None)
    return out


def _seeds_text(seeds: Sequence[int]) -> str:
    seeds = list(seeds)
    return str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]} (first of {len(seeds)}: {seeds[0]}-{seeds[-1]})"


def write_figures(out_dir: Path, result: dict) -> list[Path]:
    """Figure 6 (error norm, manual vs tuned [vs static]) and figure 7 (the five gains over time), of
    the first seed; titles name the scenario, trajectory, seed, checkpoint and static gains file."""
    from quadgen.analysis import figures

    logs = result["_logs"]
    out_dir.mkdir(parents=True, exist_ok=True)
    t = logs["manual"].t
    names = {"manual": "manual gains", "static": "static optimum", "tuned": "RL fine-tuned"}
    series = {names[name]: log.agent_err[:, 0] for name, log in logs.items()}
    facts = {"scenario": result["scenario"], "trajectory": Path(result["trajectory"]).name,
             "seed": _seeds_text(result["seeds"]), "checkpoint": Path(result["checkpoint"]).name,
             "static gains": Path(result["static_gains"]).name if result.get("static_gains") else None}
    p6, p7 = out_dir / "fig6_error_norm.png", out_dir / "fig7_gains.png"
    figures.plot_error_norm(t[1:], series, p6, corners=result.get("_corners"),
                            title=figures.title_lines("Figure 6: attitude error norm", **facts))
    figures.plot_gains(t[1:], logs["tuned"].gains[:, 0], list(layout.TUNED_GAINS), p7,
                       title=figures.title_lines("Figure 7: inner-loop gains of the RL agent", **facts),
                       reference=result.get("_manual_tuned"), label="RL fine-tuned", reference_label="manual")
    return [p6, p7]


def format_table(res: dict) -> str:
    """The paper's table: RMSE manual, [static,] tuned, change in %."""
    rows = [("manual gains", res["manual_rmse"], 0.0)]
    if "static_rmse" in res:
        rows.append(("static optimum", res["static_rmse"], res["static_change_pct"]))
    rows.append(("RL fine-tuned", res["tuned_rmse"], res["change_pct"]))
    lines = [f"RMSE of ||e_eta|| over the flight, scenario '{res['scenario']}', trajectory {res['trajectory']} "
             f"(seeds {res['seeds']})", f"  agent: {res['checkpoint']}",
             f"  {'gains':16s} {'RMSE (rad)':>12s} {'change':>9s}"]
    lines += [f"  {name:16s} {value:12.5e} {pct:+8.1f} %" for name, value, pct in rows]
    if "tuned_vs_static_pct" in res:
        line = f"  RL fine-tuned vs static optimum: {res['tuned_vs_static_pct']:+.2f} %"
        if res.get("tuned_vs_static_seeds", 0) > 1:
            line += (f" (per seed {res['tuned_vs_static_mean_pct']:+.2f} +- {res['tuned_vs_static_sem_pct']:.2f} %,"
                     f" better on {res['tuned_vs_static_wins']} of {res['tuned_vs_static_seeds']})")
        lines.append(line)
    if res.get("paper_task"):
        lines.append("  (paper, simulation: 12.75e-3 manual vs 11.17e-3 tuned, -12.4 %)")
    return "\n".join(lines)


def evaluate_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen evaluate`."""
    from quadgen.io import jsonout
    from quadgen.io.atomic import write_text
    from quadgen.io.inputs import positive_int, seed
    from quadgen.io.outputs import check_output_dir
    from quadgen.io.params_record import params_note, params_summary, params_toml
    from quadgen.model.params import load_params
    from quadgen.rl.checkpoint import load_actor
    from quadgen.sim.gains_file import load_gains
    from quadgen.sim.plant_params import load_plant_params, plant_toml
    from quadgen.sim.scenarios import get_scenario, scenario_names
    from quadgen.sim.user_inputs import flight_trajectory

    parser = argparse.ArgumentParser(
        prog="quadgen evaluate",
        description="The paper's table (RMSE of ||e_eta||: manual gains, static optimum, RL fine-tuned) and "
                    "figures 6-7: every gain setting flies the same scenario with the same seeds.")
    parser.add_argument("checkpoint", nargs="?", type=Path,
                        help="a quadgen train checkpoint (default: the agent shipped for the scenario, "
                             "quadgen/data/agent_<scenario>.pt, else quadgen/data/default_agent.pt)")
    parser.add_argument("--scenario", default="nominal",
                        help=f"disturbance scenario: {', '.join(scenario_names())} "
                             "or a scenario TOML file (default nominal)")
    parser.add_argument("--trajectory", default="paper",
                        help="paper (default), helix, or a CSV file with columns t,x,y,z,yaw (NED, m, rad)")
    parser.add_argument("--seed", type=seed, default=0, help="first disturbance seed (default 0)")
    parser.add_argument("--seeds", type=positive_int, default=1, metavar="K",
                        help="number of seeded flights averaged, seeds SEED to SEED+K-1 (default 1)")
    parser.add_argument("--static", default="auto",
                        help="static gains TOML to compare, 'auto' (quadgen/data/static_<scenario>.toml where "
                             "shipped; default) or 'none'")
    parser.add_argument("--params", type=Path, metavar="FILE", help="parameter TOML overriding the defaults")
    parser.add_argument("--plant-params", type=Path, metavar="FILE",
                        help="plant-parameter TOML: the simulated vehicle differs from the controller's model "
                             "([vehicle] mass, inertia, arm, Tmax over --params; [plant] drag_xy, drag_z, "
                             "motor_tau_s); docs/robustness.md")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="folder for fig6_error_norm.png, fig7_gains.png and params_used.toml")
    parser.add_argument("--no-guard", action="store_true",
                        help="fly the raw policy, without the deployed agent's run-time guard (docs/guard.md)")
    parser.add_argument("--json", action="store_true", help="print one JSON object (with a units map) instead")
    args = parser.parse_args(argv)
    # Every input, then the outputs, before any flight.
    params = load_params(args.params)
    scen = get_scenario(args.scenario)  # a name or a scenario file; its name picks the shipped agent
    plant = load_plant_params(args.plant_params, params) if args.plant_params is not None else None
    flight_trajectory(args.trajectory, params)
    ckpt = args.checkpoint if args.checkpoint is not None else shipped_agent(scen)
    load_actor(ckpt, obs_dim=layout.N_OBS, act_dim=layout.N_TUNED)
    if args.static == "auto":
        static = shipped_static(scen)
    elif args.static == "none":
        static = None
    else:
        static = Path(args.static)
        load_gains(static, params)
    if args.out is not None:
        check_output_dir(args.out)
    note = params_note(params)
    if note:
        print(note, file=sys.stderr)
    res = evaluate(ckpt, args.scenario, args.trajectory, range(args.seed, args.seed + args.seeds), static, params,
                   plant=plant, guard=not args.no_guard)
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
            print(f"  figures in {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(evaluate_main(sys.argv[1:]))
