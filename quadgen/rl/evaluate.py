"""The paper's table (section 5.2-5.3) and the static baseline: what `quadgen evaluate` flies.

Manual gains, the static-optimal gains (when a gains file is given or shipped for the scenario) and the
tuned gains of the agent fly the same scenario with the same seeds; the RMSE of ||e_eta|| (true
attitude) over the flight is compared.

A flight that diverged (left the flight envelope, :mod:`quadgen.sim.engine.divergence`) has no RMSE: its
per-seed value is null, and so is the mean of its gain setting (and every change computed from it),
so that a lost vehicle never averages into a plausible figure; ``diverged`` lists, per setting, the
seed, time and reason of each.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from quadgen.model import layout
from quadgen.model.params import load_params
from quadgen.rl.checkpoint import load_actor
from quadgen.rl.threads import one_torch_thread
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.user_inputs import is_paper_task
from quadgen.sim.engine.divergence import summary_line
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.metrics import rmse

if TYPE_CHECKING:
    import torch

__all__ = ["UNITS", "actor_policy", "evaluate", "format_table", "paired_change"]

#: Units of the keys of the JSON report (every RMSE is of ||e_eta||).
UNITS = {"manual_rmse": "rad", "static_rmse": "rad", "tuned_rmse": "rad", "per_seed_rmse": "rad",
         "change_pct": "%", "static_change_pct": "%", "tuned_vs_static_pct": "%", "tuned_vs_static_mean_pct": "%",
         "tuned_vs_static_sem_pct": "%", "tuned_vs_static_wins": "seeds", "tuned_vs_static_seeds": "seeds"}


def actor_policy(actor: torch.nn.Module):
    """Observations (N, 12) -> actions (N, 5), the float32 torch actor."""
    import torch


    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        return actor(torch.as_tensor(np.asarray(obs, dtype=np.float32))).numpy().astype(float)

    policy.observation = getattr(actor, "observation", "paper")  # type: ignore[attr-defined]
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
             guard: Mapping[str, np.ndarray] | None = None) -> dict:
    """Fly manual, static (optional) and tuned on the same seeds; metrics averaged over the seeds
    (``plant``: a :class:`quadgen.sim.conditions.plant_params.PlantSpec` of a simulated vehicle that differs from
    the controller's model).  ``guard``: the arrays of the run-time guard (docs/guard.md) the tuned
    flight goes through, as the C autopilot flies it; for the deployed agent they are
    ``quadgen.deploy.envelope.guard_arrays(checkpoint)``.  None flies the raw policy.

    The checkpoint's actor and the static gains are read and checked (an actor for another
    observation vector is a CheckpointError) before anything flies."""
    params = params or load_params()
    seeds = list(seeds)
    actor = load_actor(checkpoint, obs_dim=layout.N_OBS, act_dim=layout.N_TUNED)
    static = load_gains(static_gains, params) if static_gains is not None else None
    flight = make_flight(params, scenario, trajectory, len(seeds), backend, plant=plant)
    logs = {"manual": fly(flight, seeds, gains=params.gains.to_vector())}
    if static is not None:
        logs["static"] = fly(flight, seeds, gains=static)
    with one_torch_thread():  # the actor's small layers: one thread (quadgen/rl/threads.py)
        logs["tuned"] = fly(flight, seeds, policy=actor_policy(actor), guard=guard)
    out: dict = {"scenario": getattr(scenario, "name", scenario), "trajectory": str(trajectory), "seeds": seeds,
                 "checkpoint": str(checkpoint),
                 "paper_task": is_paper_task(scenario, trajectory, params) and (plant is None
                                                                                or not plant.differs_from(params))}
    if plant is not None:
        out["plant_params"] = plant.source
    out["guard"] = guard is not None
    if guard is not None:
        out["guard_engaged_share"] = float(np.mean(logs["tuned"].meta["guard_weight"] < 1.0 - 1e-3))
    per_seed = {name: np.where(log.diverged, np.nan, np.asarray(rmse(log.agent_err.T), dtype=float))
                for name, log in logs.items()}
    out["diverged"] = {name: [{"seed": s, **d.to_dict()} for s, d in zip(seeds, log.divergence, strict=True)
                              if d is not None] for name, log in logs.items()}
    out["_diverged_lines"] = {name: summary_line(name, log.divergence, seeds) for name, log in logs.items()
                              if log.diverged.any()}
    for name, values in per_seed.items():
        out[f"{name}_rmse"] = float(np.mean(values))  # NaN (null) where a seed diverged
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


def _row(label: str, value: float, pct: float, diverged: str | None) -> str:
    if diverged is not None:
        return f"  {label:16s} {'-':>12s} {'-':>9s}   {diverged}"
    change = f"{pct:+8.1f} %" if np.isfinite(pct) else f"{'-':>8s}  "
    return f"  {label:16s} {value:12.5e} {change}"


def format_table(res: dict) -> str:
    """The paper's table: RMSE manual, [static,] tuned, change in %; a setting with a diverged flight
    says so instead of a figure."""
    lost = res.get("_diverged_lines", {})
    rows = [("manual gains", "manual", res["manual_rmse"], 0.0)]
    if "static_rmse" in res:
        rows.append(("static optimum", "static", res["static_rmse"], res["static_change_pct"]))
    rows.append(("RL fine-tuned", "tuned", res["tuned_rmse"], res["change_pct"]))
    lines = [f"RMSE of ||e_eta|| over the flight, scenario '{res['scenario']}', trajectory {res['trajectory']} "
             f"(seeds {res['seeds']})", f"  agent: {res['checkpoint']}",
             f"  {'gains':16s} {'RMSE (rad)':>12s} {'change':>9s}"]
    lines += [_row(label, value, pct, lost.get(name)) for label, name, value, pct in rows]
    if "tuned_vs_static_pct" in res and not {"tuned", "static"} & set(lost):
        line = f"  RL fine-tuned vs static optimum: {res['tuned_vs_static_pct']:+.2f} %"
        if res.get("tuned_vs_static_seeds", 0) > 1:
            line += (f" (per seed {res['tuned_vs_static_mean_pct']:+.2f} +- {res['tuned_vs_static_sem_pct']:.2f} %,"
                     f" better on {res['tuned_vs_static_wins']} of {res['tuned_vs_static_seeds']})")
        lines.append(line)
    if res.get("paper_task") and not lost:
        lines.append("  (paper, simulation: 12.75e-3 manual vs 11.17e-3 tuned, -12.4 %)")
    return "\n".join(lines)
