"""Where online gain adaptation can pay: conditions that change during a flight, and the headroom.

A single static gain set must compromise where the vehicle changes in flight (quadgen/data/conditions:
a payload picked up or dropped, battery sag, a hot ESC, one motor weaker, wind that starts, doubles or
turns; quadgen/sim/conditions/changes.py)
or the task does (``hover_fast_switch``: the hovers and the circle of the paper's circuit as two phases).  Per
cell (a condition pinned to one named change, :func:`quadgen.sim.conditions.changes.pinned`, on a
scenario and a trajectory of the paper's controller), on the same ``--seeds`` evaluation seeds:

- ``static``: the matrix-wide static set (quadgen/data/static_matrix.toml), what the agent must beat;
- ``cell_static``: the best single static set for the cell (CMA-ES, 5 actions, on ``--train-seeds``
  other seeds): what knowing the condition, but not its time, is worth;
- ``oracle``: the best static set for each phase, switched at the true time of each vehicle's change
  (for a ramp, its middle): CMA-ES over 2 x 5 actions from the cell's static optimum, on the train
  seeds.  It bounds what an adaptation that notices the change can win with piecewise-static gains;
- ``agent``: the agent of ``--agent`` (default the shipped one), through its run-time guard, as deployed;
  ``shipped_agent``: the shipped agent (quadgen/data/default_agent.pt, trained on stationary
  conditions, not these), the same way; and ``manual``.

Each figure is the mean over the seeds of the per-seed RMSE of ||e_eta||; the changes are paired per
seed (``quadgen.rl.evaluate.paired_change``): headroom_pct = oracle vs static, agent_vs_static_pct
(with its standard error), share_of_headroom = (static - agent) / (static - oracle).  Writes
bench/results/adaptation_varying.json; its ``sih`` list: the cells of the PX4 comparison
(bench/results/px4_vs_stock.json, ``quadgen px4 --matrix``) whose SIH vehicle changes during the
flight (``--change``: a payload, battery sag with hotter motors), stock PX4 against the deployed
controller static and with the agent (``--sih-only`` rewrites that list alone).

    .venv/bin/python bench/adaptation_varying.py [--seeds 16] [--train-seeds 8] [--iters 25] [--quick]
                                                 [--agent CHECKPOINT]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import cma
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.model import layout, load_params  # noqa: E402
from quadgen.rl.evaluate import actor_policy, paired_change  # noqa: E402
from quadgen.rl.shipped import shipped  # noqa: E402
from quadgen.robustness.runner import load_candidate  # noqa: E402
from quadgen.sim.conditions import changes  # noqa: E402
from quadgen.sim.conditions.gains_file import action_for_gains, load_gains  # noqa: E402
from quadgen.sim.engine.divergence import divergences  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.scoring.metrics import rmse  # noqa: E402

#: (condition, scenario, the flown vehicle's motor time constant in s): every cell in Dryden turbulence
#: with gusts (``wind``: the seeds differ), the hot ESC on a vehicle with a 50 ms motor lag (0.08-0.11 s
#: once hot; the paper's vehicle has none).  Each condition pinned to the end of its range farthest
#: from 1 (changes.pinned).
CONDITIONS: tuple[tuple[str, str, float], ...] = (
    ("payload_pickup", "wind", 0.0),
    ("payload_drop", "wind", 0.0),
    ("battery_sag", "wind", 0.0),
    ("hot_esc", "wind", 0.05),
    ("weak_motor", "wind", 0.0),
    ("wind_starts", "wind", 0.0),
    ("wind_doubles", "wind", 0.0),
    ("wind_turns", "wind", 0.0),
    ("hover_fast_switch", "wind", 0.0),
)
TRAJECTORIES: tuple[str, ...] = ("paper", "figure8")
#: Not a change of the vehicle: the switch between hovering and tracking the circle within the paper's
#: circuit (its corners), the vehicle as it is; flown on the paper's circuit only.
HOVER_FAST = "hover_fast_switch"
EVAL_SEED0, TRAIN_SEED0 = 200, 1000
SIH_NOTE = ("from bench/results/px4_vs_stock.json (PX4 v1.14.0 SITL + SIH, 3 runs a cell, medians): the "
            "deployed cascade controller with the actor off (quadgen_static) and on (quadgen_agent) against stock "
            "PX4; position RMSE in m over the settled windows (docs/px4_sih.md)")


def second_phase(flight) -> np.ndarray:
    """(agent steps, N): True where each vehicle flies its second phase this episode.  For a condition:
    from its change on (its first change; a ramp's middle).  For :data:`HOVER_FAST`: on the circle of
    the paper's circuit (between its corners), the hovers, the take-off and the landing the first."""
    k = np.arange(flight.episode_steps)[:, None]
    period = flight.params.agent.period_s
    d = flight.change_draw
    if d is None:
        t2, t3 = flight.trajectory.corner_times
        return np.broadcast_to((k * period >= t2) & (k * period < t3), (flight.episode_steps, flight.num_envs))
    t = d.at_s[0] + 0.5 * d.condition.changes[0].ramp_s
    return k >= np.round(t / period).astype(int)[None, :]


def fly_phases(flight, seeds: list[int], n1: np.ndarray, n2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-vehicle RMSE with actions ``n1`` (N, 5) in each vehicle's first phase and ``n2`` in its
    second (:func:`second_phase`), and per vehicle whether its flight diverged
    (quadgen.sim.engine.divergence, as every flight is checked)."""
    res = flight.reset(seeds)
    phase2 = second_phase(flight)
    g1, g2 = flight.gains_for_action(n1), flight.gains_for_action(n2)
    xs, refs, errs = [res.x], [res.ref], [res.err_norm]
    for k in range(flight.episode_steps):
        res = flight.agent_step(np.where(phase2[k][:, None], g2, g1))
        xs.append(res.x)
        refs.append(res.ref)
        errs.append(res.err_norm)
    t = np.arange(len(errs)) * flight.params.agent.period_s
    lost = np.array([d is not None for d in divergences(t, np.stack(xs), np.stack(refs), np.stack(errs))])
    return rmse(np.stack(errs)[1:].T), lost


def search(objective, x0: np.ndarray, iters: int, popsize: int = 10) -> np.ndarray:
    """CMA-ES over actions in [-1, 1] (clipped) from ``x0``; the best mean RMSE found."""
    es = cma.CMAEvolutionStrategy(x0, 0.25, {"popsize": popsize, "maxiter": iters, "seed": 1, "verbose": -9,
                                             "bounds": [-1.0, 1.0]})
    while not es.stop():
        xs = np.array(es.ask())
        es.tell(list(xs), list(objective(xs)))
    return np.array(es.result.xbest)


def pinned_condition(name: str):
    """The cell's condition pinned to its named change (None for :data:`HOVER_FAST`)."""
    return None if name == HOVER_FAST else changes.pinned(changes.get_condition(name))


def cell_flight(params, name: str, scenario: str, motor_tau_s: float, trajectory: str, n: int):
    """A flight of ``n`` vehicles of the cell: the paper's controller on a vehicle with that motor lag, the
    pinned condition set."""
    params = dataclasses.replace(params, vehicle=dataclasses.replace(params.vehicle, motor_tau_s=motor_tau_s))
    f = make_flight(params, scenario, trajectory, n, "c")
    cond = pinned_condition(name)
    if cond is not None:
        f.set_changes(cond)
    return f


def cell_list(names: list[str] | None = None) -> list[tuple[tuple[str, str, float], str]]:
    """The cells (condition, trajectory) of the conditions ``names`` (default all), in the record's order."""
    chosen = [c for c in CONDITIONS if names is None or c[0] in names]
    return [(c, t) for c in chosen for t in TRAJECTORIES if c[0] != HOVER_FAST or t == "paper"]


def cell(params, name: str, scenario: str, motor_tau_s: float, trajectory: str, eval_seeds: list[int],
         train_seeds: list[int], iters: int, static_n: np.ndarray, agents: dict) -> dict:
    cond = pinned_condition(name)
    t0 = time.perf_counter()
    popsize, k = 10, len(train_seeds)

    def flight(n: int):
        return cell_flight(params, name, scenario, motor_tau_s, trajectory, n)

    train = flight(popsize * k)
    seeds_pop = [s for _ in range(popsize) for s in train_seeds]

    def static_objective(xs: np.ndarray) -> np.ndarray:
        n = np.repeat(xs, k, axis=0)
        return fly_phases(train, seeds_pop, n, n)[0].reshape(popsize, k).mean(axis=1)

    cell_n = search(static_objective, static_n.copy(), iters)

    def oracle_objective(xs: np.ndarray) -> np.ndarray:
        n = np.repeat(xs, k, axis=0)
        return fly_phases(train, seeds_pop, n[:, :5], n[:, 5:])[0].reshape(popsize, k).mean(axis=1)

    oracle_n = search(oracle_objective, np.concatenate([cell_n, cell_n]), iters)
    m = len(eval_seeds)
    ev = flight(m)
    tile = lambda n: np.tile(n, (m, 1))  # noqa: E731
    flown = {"static": fly_phases(ev, eval_seeds, tile(static_n), tile(static_n)),
             "manual": fly_phases(ev, eval_seeds, tile(np.zeros(5)), tile(np.zeros(5))),
             "cell_static": fly_phases(ev, eval_seeds, tile(cell_n), tile(cell_n)),
             "oracle": fly_phases(ev, eval_seeds, tile(oracle_n[:5]), tile(oracle_n[5:]))}
    for key, agent in agents.items():
        log = fly(ev, eval_seeds, policy=actor_policy(agent.actor), guard=agent.guard)
        flown[key] = (rmse(log.agent_err.T), log.diverged)
    out = {key: v[0] for key, v in flown.items()}
    head = paired_change(out["oracle"], out["static"], "h")
    ag = paired_change(out["agent"], out["static"], "a")
    shipped_ag = paired_change(out["shipped_agent"], out["static"], "s")
    gap = out["static"].mean() - out["oracle"].mean()
    if cond is None:
        change = {"quantity": "trajectory", "phases": "take-off, hover, hover and landing | the circle",
                  "at_s": list(ev.trajectory.corner_times)}
    else:
        c = cond.changes[0]
        change = {"quantity": c.quantity, "at_s": c.at_s[0], "factor": c.factor[0], "ramp_s": c.ramp_s}
        if c.quantity == "motor_thrust":
            change["motor"] = "drawn per seed" if not c.motor else c.motor
        if c.quantity == "wind":
            change.update(initial=c.initial, turn_deg=c.turn_deg[0])
    row = {"condition": name, "scenario": scenario, "trajectory": trajectory, "seeds": m, "motor_tau_s": motor_tau_s,
           "change": change,
           **{f"{key}_rmse": float(v.mean()) for key, v in out.items()},
           "headroom_pct": -head["h_mean_pct"], "headroom_sem_pct": head["h_sem_pct"],
           "cell_static_vs_static_pct": paired_change(out["cell_static"], out["static"], "c")["c_mean_pct"],
           "agent_vs_static_pct": ag["a_mean_pct"], "agent_vs_static_sem_pct": ag["a_sem_pct"],
           "agent_vs_manual_pct": paired_change(out["agent"], out["manual"], "m")["m_mean_pct"],
           "share_of_headroom": float((out["static"].mean() - out["agent"].mean()) / gap) if gap > 0 else None,
           "shipped_agent_vs_static_pct": shipped_ag["s_mean_pct"],
           "shipped_agent_vs_static_sem_pct": shipped_ag["s_sem_pct"],
           "oracle_actions": [oracle_n[:5].tolist(), oracle_n[5:].tolist()], "cell_static_action": cell_n.tolist(),
           "diverged": {key: int(np.sum(v[1])) for key, v in flown.items()},
           "wall_s": round(time.perf_counter() - t0, 1)}
    return row


def sih_cells(matrix: Path) -> list[dict]:
    """The changing-vehicle cells of the PX4 comparison record: per mission and change, each
    controller's medians over its runs, and the agent against the static set (position RMSE)."""
    if not matrix.is_file():
        return []
    cells = [c for c in json.loads(matrix.read_text())["cells"] if "changes" in (c.get("vehicle") or {})]
    keys = ("runs", "lost_control_runs", "position_rmse_m", "position_rmse_truth_m", "att_err_rmse_rad",
            "max_tilt_deg")
    rows: dict[tuple[str, str], dict] = {}
    for c in cells:
        row = rows.setdefault((c["mission"], c["vehicle"]["changes"]),
                              {"mission": c["mission"], "vehicle": c["vehicle"], "controllers": {}})
        row["controllers"][c["controller"]] = {k: c.get(k) for k in keys}
    out = []
    for row in rows.values():
        ctl = row["controllers"]
        agent, static = ctl.get("quadgen_agent", {}), ctl.get("quadgen_static", {})
        if agent.get("position_rmse_m") and static.get("position_rmse_m"):
            row["agent_vs_static_position_pct"] = round((agent["position_rmse_m"] / static["position_rmse_m"] - 1)
                                                        * 100, 1)
        if ctl.get("stock", {}).get("position_rmse_m") and static.get("position_rmse_m"):
            row["static_vs_stock_position_pct"] = round((static["position_rmse_m"] / ctl["stock"]["position_rmse_m"]
                                                         - 1) * 100, 1)
        out.append(row)
    return out


def agent_name(path: Path | None) -> str:
    """The record's name of the flown agent: its path within the repository (the shipped one by default)."""
    if path is None:
        return "quadgen/data/default_agent.pt"
    root = Path(__file__).resolve().parent.parent
    full = path.resolve()
    return str(full.relative_to(root)) if full.is_relative_to(root) else path.name


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=16, help="evaluation seeds (200, 201, ...)")
    p.add_argument("--train-seeds", type=int, default=8, help="search seeds (1000, 1001, ...)")
    p.add_argument("--iters", type=int, default=25, help="CMA-ES iterations per search")
    p.add_argument("--quick", action="store_true", help="one cell, few seeds: a check of the script")
    p.add_argument("--conditions", nargs="+", default=None, choices=[c[0] for c in CONDITIONS],
                   help="fly only these conditions' cells and put them into the record in place of their old "
                        "rows (the other rows kept)")
    p.add_argument("--agent", type=Path, default=None, metavar="CHECKPOINT",
                   help="the agent to fly (through the guard of its .envelope.json; default the shipped one, which "
                        "is flown beside it as shipped_agent)")
    p.add_argument("--sih-only", action="store_true", help="rewrite only the record's sih list (from the PX4 record)")
    args = p.parse_args()
    matrix = Path(__file__).resolve().parent / "results" / "px4_vs_stock.json"
    if args.sih_only:
        path = Path(__file__).resolve().parent / "results" / "adaptation_varying.json"
        result = json.loads(path.read_text())
        result["sih"] = sih_cells(matrix)
        result["sih_note"] = SIH_NOTE
        print(f"wrote {write_json(path.name, result)}")
        return
    params = load_params()
    static_n = action_for_gains(load_gains(shipped("static_matrix.toml"), params), params)
    shipped_agent = load_candidate(None, params)
    agents = {"agent": load_candidate(args.agent, params) if args.agent else shipped_agent,
              "shipped_agent": shipped_agent}
    eval_seeds = list(range(EVAL_SEED0, EVAL_SEED0 + (4 if args.quick else args.seeds)))
    train_seeds = list(range(TRAIN_SEED0, TRAIN_SEED0 + (2 if args.quick else args.train_seeds)))
    chosen = [c for c in CONDITIONS if args.conditions is None or c[0] in args.conditions]
    cells = cell_list(args.conditions)[: 1 if args.quick else None]
    rows, t0 = [], time.perf_counter()
    for (name, scenario, tau), trajectory in cells:
        row = cell(params, name, scenario, tau, trajectory, eval_seeds, train_seeds,
                   3 if args.quick else args.iters, static_n, agents)
        rows.append(row)
        print(f"{name} x {trajectory}: static {row['static_rmse']:.5f}, oracle {row['oracle_rmse']:.5f} "
              f"(headroom {row['headroom_pct']:+.2f} %), cell static {row['cell_static_rmse']:.5f}, agent "
              f"{row['agent_rmse']:.5f} ({row['agent_vs_static_pct']:+.2f} +- {row['agent_vs_static_sem_pct']:.2f} %),"
              f" manual {row['manual_rmse']:.5f}; {row['wall_s']} s", flush=True)
    assert layout.N_TUNED == 5
    name = "adaptation_varying_quick.json" if args.quick else "adaptation_varying.json"
    if args.conditions is not None and not args.quick:     # the other conditions' rows as they were
        before = json.loads((Path(__file__).resolve().parent / "results" / name).read_text())
        earlier = before.get("earlier_timing", []) + [before["timing"]]
        old = before["cells"]
        flown = {(r["condition"], r["trajectory"]) for r in rows}
        order = {(c[0], t): i for i, (c, t) in enumerate((c, t) for c in CONDITIONS for t in TRAJECTORIES)}
        rows = sorted([r for r in old if (r["condition"], r["trajectory"]) not in flown] + rows,
                      key=lambda r: order.get((r["condition"], r["trajectory"]), len(order)))
    result = {"matrix": "quick" if args.quick else "full", "static_set": "quadgen/data/static_matrix.toml",
              "agent": agent_name(args.agent), "shipped_agent": "quadgen/data/default_agent.pt",
              "train_seeds": train_seeds, "cells": rows,
              "sih": sih_cells(matrix), "sih_note": SIH_NOTE,
              "timing": {"wall_s": round(time.perf_counter() - t0, 1), "load_average_1_5_15": list(os.getloadavg()),
                         "cpus": os.cpu_count(), "conditions": [c[0] for c in chosen]}}
    if args.conditions is not None and not args.quick:
        result["earlier_timing"] = earlier
    print(f"wrote {write_json(name, result)}")


if __name__ == "__main__":
    main()
