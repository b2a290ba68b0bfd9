"""`quadgen evaluate`: the paper's table (section 5.2-5.3) and figures 6-7, plus the static baseline.

Manual gains, the static-optimal gains (when a gains file is given or shipped for the scenario) and the
tuned gains of the agent fly the same scenario with the same seeds; the RMSE of ||e_eta|| (true
attitude) over the flight is compared.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from quadgen.model import layout


def shipped(name: str) -> Path | None:
    """A file shipped in quadgen/data, or None."""
    path = Path(str(resources.files("quadgen.data").joinpath(name)))
    return path if path.is_file() else None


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
             static_gains: Path | None = None, params=None, backend: str = "c") -> dict:
    """Fly manual, static (optional) and tuned on the same seeds; metrics averaged over the seeds."""
    from quadgen.analysis.metrics import rmse
    from quadgen.model.params import load_params
    from quadgen.rl.checkpoint import load_actor
    from quadgen.sim.env import make_flight
    from quadgen.sim.gains_file import load_gains
    from quadgen.sim.runner import fly

    params = params or load_params()
    seeds = list(seeds)
    flight = make_flight(params, scenario, trajectory, len(seeds), backend)
    logs = {"manual": fly(flight, seeds, gains=params.gains.to_vector())}
    if static_gains is not None:
        logs["static"] = fly(flight, seeds, gains=load_gains(static_gains, params))
    logs["tuned"] = fly(flight, seeds, policy=actor_policy(load_actor(checkpoint)))
    out: dict = {"scenario": scenario, "trajectory": str(trajectory), "seeds": seeds, "checkpoint": str(checkpoint)}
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
    out["_logs"] = logs
    return out


def write_figures(out_dir: Path, result: dict) -> list[Path]:
    """Figure 6 (error norm, manual vs tuned [vs static]) and figure 7 (the five gains over time)."""
    from quadgen.analysis import figures

    logs = result["_logs"]
    out_dir.mkdir(parents=True, exist_ok=True)
    t = logs["manual"].t
    series = {name: log.agent_err[:, 0] for name, log in logs.items()}
    p6, p7 = out_dir / "fig6_error_norm.png", out_dir / "fig7_gains.png"
    figures.plot_error_norm(t[1:], series, p6)
    figures.plot_gains(t[1:], logs["tuned"].gains[:, 0], list(layout.TUNED_GAINS), p7)
    return [p6, p7]


def format_table(res: dict) -> str:
    """The paper's table: RMSE manual, [static,] tuned, change in %."""
    rows = [("manual gains", res["manual_rmse"], 0.0)]
    if "static_rmse" in res:
        rows.append(("static optimum", res["static_rmse"], res["static_change_pct"]))
    rows.append(("RL fine-tuned", res["tuned_rmse"], res["change_pct"]))
    lines = [f"RMSE of ||e_eta|| over the flight, scenario '{res['scenario']}' (seeds {res['seeds']})",
             f"  {'gains':16s} {'RMSE (rad)':>12s} {'change':>9s}"]
    lines += [f"  {name:16s} {value:12.5e} {pct:+8.1f} %" for name, value, pct in rows]
    if "tuned_vs_static_pct" in res:
        line = f"  RL fine-tuned vs static optimum: {res['tuned_vs_static_pct']:+.2f} %"
        if res.get("tuned_vs_static_seeds", 0) > 1:
            line += (f" (per seed {res['tuned_vs_static_mean_pct']:+.2f} +- {res['tuned_vs_static_sem_pct']:.2f} %,"
                     f" better on {res['tuned_vs_static_wins']} of {res['tuned_vs_static_seeds']})")
        lines.append(line)
    lines.append("  (paper, simulation: 12.75e-3 manual vs 11.17e-3 tuned, -12.4 %)")
    return "\n".join(lines)


def evaluate_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen evaluate`."""
    from quadgen.model.params import ParamsError, load_params
    from quadgen.sim.scenarios import get_scenario
    from quadgen.sim.trajectories import get_trajectory

    parser = argparse.ArgumentParser(prog="quadgen evaluate", description="Manual vs static vs RL-tuned gains.")
    parser.add_argument("checkpoint", nargs="?",
                        help="a quadgen train checkpoint (default: the agent shipped for the scenario, "
                             "quadgen/data/agent_<scenario>.pt, else quadgen/data/default_agent.pt)")
    parser.add_argument("--scenario", default="nominal")
    parser.add_argument("--trajectory", default="paper")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--seeds", type=int, default=1, help="number of seeded flights averaged")
    parser.add_argument("--static", default="auto",
                        help="static gains TOML to compare, 'auto' (the shipped one for the scenario) or 'none'")
    parser.add_argument("--params", help="parameter TOML overriding the defaults")
    parser.add_argument("--out", type=Path, help="folder for the figures")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    params = load_params(args.params)
    get_scenario(args.scenario)
    get_trajectory(args.trajectory, params.trajectory)
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    from quadgen.deploy.export_cli import DEFAULT_AGENT

    # without a checkpoint: the agent shipped for the scenario (agent_<scenario>.pt), else the default one
    ckpt = Path(args.checkpoint) if args.checkpoint else (shipped(f"agent_{args.scenario}.pt") or DEFAULT_AGENT)
    if not ckpt.is_file() and not args.checkpoint:
        raise ParamsError("no checkpoint given and no shipped default agent (quadgen/data/default_agent.pt)")
    if args.static == "auto":
        static = shipped(f"static_{args.scenario}.toml")
    elif args.static == "none":
        static = None
    else:
        static = Path(args.static)
    res = evaluate(ckpt, args.scenario, args.trajectory, range(args.seed, args.seed + args.seeds), static, params)
    files = write_figures(args.out, res) if args.out else []
    public = {k: v for k, v in res.items() if not k.startswith("_")}
    if files:
        public["files"] = [str(p) for p in files]
    if args.json:
        print(json.dumps(public))
    else:
        print(format_table(res))
        if files:
            print(f"  figures in {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(evaluate_main(sys.argv[1:]))
