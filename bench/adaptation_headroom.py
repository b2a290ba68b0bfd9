"""How much can *online* gain adaptation gain over the best static gains?  A direct policy search.

An agent can only beat the static optimum where the best gains depend on the situation.  This
measures that headroom without reinforcement learning: CMA-ES searches a small state-feedback gain
policy around the static optimum n0,

    n = clip(n0 + W f(S), -1, 1),   f = (|e_phi|, |e_theta|, |e_psi|) / 0.2 rad, ||e_p,xy|| / 1 m,
                                        |e_p,z| / 0.3 m, altitude / 2 m      (measured, as the agent sees them)

(W: 5 x 6 = 30 numbers, W = 0 is the static optimum) on ``--train-seeds`` seeded flights, then flies it
and the static optimum on ``--eval-seeds`` other seeds.  Writes bench/results/adaptation_headroom_<scenario>.json.

``--policy schedule`` searches an open-loop gain schedule instead: n = clip(n0 + W onehot(segment), -1, 1)
over ``SEGMENTS`` equal segments of the flight (5 x 9 = 45 numbers), the value of gains that follow the
phase of the task (take-off, circle, landing) rather than the state; it writes
adaptation_headroom_<scenario>_schedule.json.

    .venv/bin/python bench/adaptation_headroom.py [--scenario outdoor] [--iters 30] [--policy schedule]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cma
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_json  # noqa: E402

from quadgen.model import load_params  # noqa: E402
from quadgen.rl.evaluate import paired_change  # noqa: E402
from quadgen.rl.shipped import shipped  # noqa: E402
from quadgen.sim.conditions.gains_file import action_for_gains, load_gains  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.scoring.metrics import rmse  # noqa: E402

SEGMENTS = 9


def feedback_features(obs: np.ndarray, step: int, steps: int) -> np.ndarray:
    """(N, 12) observations S = [p, eta, e_p, e_eta] -> (N, 6) scaled features (the step is not used)."""
    e_eta, e_p = obs[:, 9:12], obs[:, 6:9]
    return np.stack([np.abs(e_eta[:, 0]) / 0.2, np.abs(e_eta[:, 1]) / 0.2, np.abs(e_eta[:, 2]) / 0.2,
                     np.linalg.norm(e_p[:, :2], axis=1), np.abs(e_p[:, 2]) / 0.3, -obs[:, 2] / 2.0], axis=1)


def schedule_features(obs: np.ndarray, step: int, steps: int) -> np.ndarray:
    """(N, SEGMENTS) one-hot of the flight segment of agent step ``step`` of ``steps`` (obs not used)."""
    out = np.zeros((len(obs), SEGMENTS))
    out[:, min(step * SEGMENTS // steps, SEGMENTS - 1)] = 1.0
    return out


POLICIES = {"feedback": (feedback_features, 6), "schedule": (schedule_features, SEGMENTS)}


def per_seed_rmse(flight, n0: np.ndarray, ws: np.ndarray, seeds: list[int], kind: str = "feedback") -> np.ndarray:
    """RMSE (len(ws), len(seeds)) of the policies W = ws[j] (5 x features each), all in one batched flight."""
    features, n_features = POLICIES[kind]
    m, k = len(ws), len(seeds)
    w = np.repeat(ws.reshape(m, 5, n_features), k, axis=0)
    step = iter(range(flight.episode_steps))  # fly() asks the policy once per agent step, in order

    def policy(obs: np.ndarray) -> np.ndarray:
        f = features(obs, next(step), flight.episode_steps)
        return np.clip(n0 + np.einsum("nij,nj->ni", w, f), -1.0, 1.0)

    log = fly(flight, [s for _ in range(m) for s in seeds], policy=policy)
    return rmse(log.agent_err.T).reshape(m, k)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="outdoor")
    parser.add_argument("--iters", type=int, default=30)
    parser.add_argument("--popsize", type=int, default=14)
    parser.add_argument("--train-seeds", type=int, default=4, help="search flights (seeds 1000, 1001, ...)")
    parser.add_argument("--eval-seeds", type=int, default=32, help="evaluation flights (seeds 0, 1, ...)")
    parser.add_argument("--policy", default="feedback", choices=list(POLICIES))
    args = parser.parse_args()
    n_features = POLICIES[args.policy][1]
    params = load_params()
    static_file = shipped(f"static_{args.scenario}.toml")
    if static_file is None:
        raise SystemExit(f"no shipped static optimum for '{args.scenario}' (quadgen optimize-gains)")
    n0 = action_for_gains(load_gains(static_file, params), params)
    train_seeds = [1000 + i for i in range(args.train_seeds)]
    eval_seeds = list(range(args.eval_seeds))
    search = make_flight(params, args.scenario, "paper", args.popsize * len(train_seeds), "c")
    t0 = time.perf_counter()
    es = cma.CMAEvolutionStrategy(np.zeros(5 * n_features), 0.3,
                                  {"popsize": args.popsize, "maxiter": args.iters, "seed": 1, "verbose": -9})
    while not es.stop():
        xs = np.array(es.ask())
        es.tell(list(xs), list(per_seed_rmse(search, n0, xs, train_seeds, args.policy).mean(axis=1)))
        print(f"iteration {es.countiter}: best search RMSE {es.result.fbest:.5f}", flush=True)
    w_best = np.array(es.result.xbest)
    check = make_flight(params, args.scenario, "paper", 2 * len(eval_seeds), "c")
    both = per_seed_rmse(check, n0, np.stack([np.zeros_like(w_best), w_best]), eval_seeds, args.policy)
    static, adaptive = both[0], both[1]
    paired = paired_change(adaptive, static, "d")
    row = {"scenario": args.scenario, "static_rmse": float(static.mean()), "adaptive_rmse": float(adaptive.mean()),
           "change_vs_static_pct": float((adaptive.mean() / static.mean() - 1.0) * 100.0),
           "per_seed_change_mean_pct": paired["d_mean_pct"], "per_seed_change_sem_pct": paired["d_sem_pct"],
           "wins": paired["d_wins"], "eval_seeds": len(eval_seeds), "train_seeds": train_seeds,
           "search_rmse_static": float(per_seed_rmse(make_flight(params, args.scenario, "paper", len(train_seeds), "c"),
                                                     n0, np.zeros((1, 5 * n_features)), train_seeds,
                                                     args.policy).mean()),
           "search_rmse_adaptive": float(es.result.fbest), "wall_s": time.perf_counter() - t0,
           "W": w_best.reshape(5, n_features).tolist(), "n0": n0.tolist(), "policy": args.policy}
    print({k: row[k] for k in ("static_rmse", "adaptive_rmse", "change_vs_static_pct", "per_seed_change_mean_pct",
                               "per_seed_change_sem_pct", "wins", "wall_s")})
    suffix = "" if args.policy == "feedback" else f"_{args.policy}"
    print(f"wrote {write_json(f'adaptation_headroom_{args.scenario}{suffix}.json', row)}")


if __name__ == "__main__":
    main()
