"""The best *static* five inner-loop gains inside the agent's box (``quadgen optimize-gains``).

The honest baseline the paper lacks (docs/spec.md section 6): CMA-ES (the ``cma`` package) over the action
n in [-1, 1]^5, gains k = k0 (1 + a n) held for the whole flight (eq 22 with a constant n), on the same
cost the comparison uses: the RMSE of ||e_eta|| over the flight, averaged over ``seeds`` flights
(the same seeds for every candidate, so a noisy scenario is a fixed, fair objective).  Each CMA-ES
generation is one batched flight of popsize x seeds vehicles.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quadgen.model import layout
from quadgen.model.params import Params
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.metrics import rmse

__all__ = ["UNITS", "StaticOptimum", "optimize_static_gains"]


@dataclass(frozen=True)
class StaticOptimum:
    """Result of the static-gain search."""

    scenario: str
    action: list[float]
    gains: dict[str, float]
    rmse: float
    manual_rmse: float
    change_pct: float
    evaluations: int
    wall_s: float
    seeds: list[int]


def _cost(flight, actions: np.ndarray, seeds: Sequence[int]) -> np.ndarray:
    """Mean RMSE over ``seeds`` for each row of ``actions`` (one batched flight)."""
    k = len(seeds)
    n_all = np.repeat(actions, k, axis=0)
    gains = flight.gains_for_action(n_all)
    log = fly(flight, [s for _ in range(len(actions)) for s in seeds], gains=gains)
    per_vehicle = rmse(log.agent_err.T)  # (N,)
    return per_vehicle.reshape(len(actions), k).mean(axis=1)


def optimize_static_gains(params: Params, scenario: str = "nominal", seeds: Sequence[int] = (0,),
                          popsize: int = 10, max_iter: int = 25, sigma0: float = 0.4, seed: int = 0,
                          backend: str = "c", verbose: bool = True, trajectory="paper", plant=None) -> StaticOptimum:
    """CMA-ES on the box [-1, 1]^5; returns the best static action found and its cost (``plant``: a
    :class:`quadgen.sim.conditions.plant_params.PlantSpec` of a simulated vehicle that differs from the model)."""
    import cma

    t0 = time.perf_counter()
    seeds = list(seeds)
    flight = make_flight(params, scenario, trajectory, popsize * len(seeds), backend, plant=plant)
    manual_flight = make_flight(params, scenario, trajectory, len(seeds), backend, plant=plant)
    manual = float(_cost(manual_flight, np.zeros((1, layout.N_TUNED)), seeds)[0])
    opts = {"bounds": [-1.0, 1.0], "popsize": popsize, "maxiter": max_iter, "seed": seed + 1, "verbose": -9,
            "tolfun": 1e-7}
    es = cma.CMAEvolutionStrategy(np.zeros(layout.N_TUNED), sigma0, opts)
    best_x, best_f, evals = np.zeros(layout.N_TUNED), manual, 1
    while not es.stop():
        xs = np.clip(np.array(es.ask()), -1.0, 1.0)
        fs = _cost(flight, xs, seeds)
        evals += len(xs)
        es.tell(list(xs), list(fs))
        i = int(np.argmin(fs))
        if fs[i] < best_f:
            best_x, best_f = xs[i].copy(), float(fs[i])
        if verbose:
            print(f"  generation {es.countiter:3d}/{max_iter}: best RMSE {best_f * 1e3:.4f} e-3 rad "
                  f"({(best_f / manual - 1) * 100:+.1f} % vs manual), {evals} flights, "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    gains = flight.gains_for_action(np.tile(best_x, (flight.num_envs, 1)))[0]
    return StaticOptimum(
        scenario=str(scenario), action=[float(v) for v in best_x],
        gains={n: float(gains[i]) for i, n in enumerate(layout.GAINS)}, rmse=best_f, manual_rmse=manual,
        change_pct=(best_f / manual - 1) * 100, evaluations=evals, wall_s=time.perf_counter() - t0, seeds=seeds,
    )


UNITS = {"action": "1 (eq 22's normalised n)", "gains": "table 4 (k_P in 1/s, k_D dimensionless)", "rmse": "rad",
         "manual_rmse": "rad", "change_pct": "%", "evaluations": "flights", "wall_s": "s"}
