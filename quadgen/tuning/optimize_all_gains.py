"""The best static set of *every* gain of a controller on the position error of the PX4 comparison's
missions (``quadgen optimize-gains --all-gains``; docs/controller.md, "Every gain, on position").

The five-gain search (:mod:`quadgen.tuning.optimize_gains`) keeps the agent's box and its cost, the
attitude error of the paper's task.  A deployable controller is judged on where the vehicle goes:
this search moves all of layout.GAINS (the position, velocity and attitude loops and the velocity
integrators), each from half to twice the controller's own, k = k0 2^u with u in [-1, 1] (a gain that
is zero stays zero), by CMA-ES on

    cost = mean over missions, motor lags and seeds of the position figure
           (quadgen.sim.scoring.px4_figures: the square of steps' settled windows, the circuit's window)

plus a penalty for a flight that diverged or tilted beyond 60 degrees (PX4's failure detector), for a
candidate that buys its position with more attitude error or motor saturation than the controller's
own plus ``effort_tolerance`` (25 %: in SIH an unconstrained optimum saturated the motors a fifth of
the circle, docs/controller.md), and for a candidate that misses a requirement (``feasible``: the
command asks for the loop margins, 6 dB and 45 deg at the largest motor lag, as the cascade was
designed).  The motor lags (50 and 120 ms by default) keep the set robust to what the comparison
flies.  The scenario should be one whose ranking of controllers is SIH's (``sih_estimator``,
docs/px4_sih.md).
Each generation is one batched flight of popsize x seeds vehicles per mission and lag.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from quadgen.model import layout
from quadgen.model.params import Params
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.reference.step_study import SquareSteps, tilt_deg
from quadgen.sim.scoring.px4_figures import circuit_window, position_figure

__all__ = ["MISSIONS", "UNITS", "AllGainsOptimum", "optimize_all_gains"]

#: The missions the cost flies: the square of position steps (position only) and the paper's circuit
#: with velocity and acceleration feed-forward, as PX4 streams them.
MISSIONS: tuple[str, ...] = ("square", "circle")
#: Each gain may move by up to this factor either way.
SPAN = 2.0
#: Saturation share always allowed above the controller's own (a start with none may saturate this much).
SAT_SLACK = 0.01
#: Tilt (deg) beyond which a flight counts as lost (PX4's FD_FAIL_R / FD_FAIL_P), and the cost it gets.
FAIL_TILT_DEG, FAIL_COST_M = 60.0, 10.0


@dataclass(frozen=True)
class AllGainsOptimum:
    """Result of the all-gains search: the gains, the cost (m) and its parts for the start and the end."""

    scenario: str
    gains: dict[str, float]
    start_gains: dict[str, float]
    cost_m: float
    start_cost_m: float
    change_pct: float
    parts_m: dict[str, float]
    start_parts_m: dict[str, float]
    att_err_rmse_rad: list[float]          # the controller's own, the optimum's (mean over the cost's flights)
    saturated_share: list[float]           # likewise
    effort_tolerance: float | None
    evaluations: int
    wall_s: float
    seeds: list[int]
    motor_lags_s: list[float]


def gains_for(k0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """k0 2^u, u clipped to [-1, 1] (rows of ``u``: candidates)."""
    return k0[None, :] * SPAN ** np.clip(u, -1.0, 1.0)


class _Cost:
    """The cost of candidates: one flight per mission and lag of candidates x seeds vehicles."""

    def __init__(self, params: Params, scenario: str, seeds: Sequence[int], lags: Sequence[float], n: int,
                 backend: str) -> None:
        self.seeds, self.square = list(seeds), SquareSteps()
        base = get_scenario(scenario)
        self.flights = {}
        for mission in MISSIONS:
            for tau in lags:
                scen = dataclasses.replace(base, name=f"{base.name}_lag{tau:g}", motor_tau_s=tau)
                traj = self.square.trajectory() if mission == "square" else "paper"
                self.flights[(mission, tau)] = make_flight(params, scen, traj, n * len(self.seeds), backend,
                                                           feedforward=mission != "square")

    def parts(self, gains: np.ndarray) -> dict[tuple[str, float], np.ndarray]:
        """(mission, lag) -> each candidate's figure (m), mean over the seeds (FAIL_COST_M if one was lost);
        :attr:`effort` keeps each candidate's ||e_eta|| RMSE (rad) and motor saturation share of the same
        flights (means over the flights)."""
        k = len(self.seeds)
        rows = np.repeat(gains, k, axis=0)
        out, att, sat = {}, [], []
        for (mission, tau), flight in self.flights.items():
            n = len(rows)
            log = fly(flight, [s for _ in range(n // k) for s in self.seeds], gains=rows)
            if mission == "square":
                fig = position_figure(log.t, log.x, log.ref, square=self.square)
            else:
                fig = position_figure(log.t, log.x, log.ref, window=circuit_window(flight.trajectory))
            lost = log.diverged | ~np.all(np.isfinite(log.x[:, :, :3]), axis=(0, 2)) \
                | (np.nan_to_num(tilt_deg(log.x), nan=180.0).max(axis=0) > FAIL_TILT_DEG)
            fig = np.where(lost | ~np.isfinite(fig), FAIL_COST_M, fig)
            out[(mission, tau)] = fig.reshape(n // k, k).mean(axis=1)
            att.append(np.sqrt(np.mean(np.nan_to_num(log.agent_err, nan=10.0) ** 2, axis=0)).reshape(n // k, k)
                       .mean(axis=1))
            sat.append(np.mean(log.saturated, axis=0).reshape(n // k, k).mean(axis=1))
        self.effort = (np.mean(att, axis=0), np.mean(sat, axis=0))
        return out

    def __call__(self, gains: np.ndarray) -> np.ndarray:
        return np.mean(np.array(list(self.parts(gains).values())), axis=0)


def optimize_all_gains(params: Params, scenario: str = "sih_estimator", seeds: Sequence[int] = (1000, 1001, 1002),
                       motor_lags_s: Sequence[float] = (0.05, 0.12), popsize: int = 12, max_iter: int = 30,
                       sigma0: float = 0.3, seed: int = 0, backend: str = "c", verbose: bool = True,
                       feasible: Callable[[np.ndarray], bool] | None = None,
                       effort_tolerance: float | None = 0.25) -> AllGainsOptimum:
    """CMA-ES over u in [-1, 1]^12 from u = 0 (the controller's own gains); the best set found.
    ``feasible(gains)``: a requirement a candidate must meet (e.g. the loop margins at the largest lag,
    quadgen.analysis.motor_lag); one that does not costs FAIL_COST_M.  ``effort_tolerance``: a candidate
    whose ||e_eta|| RMSE or motor saturation share (over the same flights) is more than this fraction
    above the controller's own (saturation: plus SAT_SLACK) costs FAIL_COST_M too; None: no such limit."""
    import cma

    t0 = time.perf_counter()
    k0 = params.gains.to_vector()
    cost = _Cost(params, scenario, seeds, motor_lags_s, popsize, backend)
    start = cost.parts(np.tile(k0, (popsize, 1)))
    start_cost = float(np.mean([v[0] for v in start.values()]))
    att0, sat0 = (float(v[0]) for v in cost.effort)
    # what the position may not be bought with: more attitude error or motor saturation than allowed
    att_max, sat_max = att0 * (1.0 + effort_tolerance), sat0 * (1.0 + effort_tolerance) + SAT_SLACK
    opts = {"bounds": [-1.0, 1.0], "popsize": popsize, "maxiter": max_iter, "seed": seed + 1, "verbose": -9,
            "tolfun": 1e-6}
    es = cma.CMAEvolutionStrategy(np.zeros(layout.N_GAINS), sigma0, opts)
    best_u, best_f, evals = np.zeros(layout.N_GAINS), start_cost, 1
    while not es.stop():
        us = np.clip(np.array(es.ask()), -1.0, 1.0)
        gs = gains_for(k0, us)
        fs = cost(gs)
        if effort_tolerance is not None:
            att, sat = cost.effort
            fs = np.where((att <= att_max) & (sat <= sat_max), fs, FAIL_COST_M)
        if feasible is not None:
            fs = np.where([feasible(g) for g in gs], fs, FAIL_COST_M)
        evals += len(us)
        es.tell(list(us), list(fs))
        i = int(np.argmin(fs))
        if fs[i] < best_f:
            best_u, best_f = us[i].copy(), float(fs[i])
        if verbose:
            print(f"  generation {es.countiter:3d}/{max_iter}: best cost {best_f:.4f} m "
                  f"({(best_f / start_cost - 1) * 100:+.1f} % vs the controller's own), {evals} candidates, "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    best = gains_for(k0, best_u[None, :])[0]
    end = cost.parts(np.tile(best, (popsize, 1)))
    att1, sat1 = (float(v[0]) for v in cost.effort)
    label = lambda key: f"{key[0]}_lag{key[1] * 1000:g}ms"  # noqa: E731
    return AllGainsOptimum(
        scenario=scenario, gains={n: float(v) for n, v in zip(layout.GAINS, best, strict=True)},
        start_gains={n: float(v) for n, v in zip(layout.GAINS, k0, strict=True)},
        cost_m=float(np.mean([v[0] for v in end.values()])), start_cost_m=start_cost,
        change_pct=(float(np.mean([v[0] for v in end.values()])) / start_cost - 1) * 100,
        parts_m={label(k): float(v[0]) for k, v in end.items()},
        start_parts_m={label(k): float(v[0]) for k, v in start.items()},
        att_err_rmse_rad=[att0, att1], saturated_share=[sat0, sat1], effort_tolerance=effort_tolerance,
        evaluations=evals,
        wall_s=time.perf_counter() - t0, seeds=list(seeds), motor_lags_s=[float(v) for v in motor_lags_s])


UNITS = {"gains": "as layout.GAINS (k_P 1/s, k_D 1, k_I 1/s^2)", "cost_m": "m", "start_cost_m": "m", "change_pct": "%",
         "parts_m": "m", "start_parts_m": "m", "att_err_rmse_rad": "rad", "saturated_share": "1",
         "effort_tolerance": "1", "evaluations": "candidates", "wall_s": "s", "motor_lags_s": "s"}
