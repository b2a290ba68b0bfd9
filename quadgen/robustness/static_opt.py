"""The best single static gain set for a whole robustness matrix, by CMA-ES (docs/robustness.md).

The static optimum of ``quadgen optimize-gains`` is tuned on one condition and one trajectory.  The
fair opponent of a robust agent is one static set for *every* cell of the matrix: CMA-ES over the
action n in [-1, 1]^5 (eq 22 with a constant n), on the mean over the matrix's cells of the RMSE of
||e_eta|| relative to the manual gains' in the same cell (a relative cost, so the outdoor cells, whose
errors are ten times the nominal ones, do not outweigh the rest), flown on *training* seeds
(``1000 + i``, those of optimize-gains: disjoint from the matrix's evaluation seeds, 4e9 + i).

Every trajectory of the matrix lasts 45 s, so one batched flight per condition holds the whole
population x trajectories x mismatches x seeds (each vehicle its own reference table and plant P).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quadgen.model import layout
from quadgen.model.params import Params
from quadgen.robustness.matrix import Matrix
from quadgen.robustness.runner import mismatch_plants
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.reference.trajectories import get_trajectory
from quadgen.sim.scoring.metrics import rmse

__all__ = ["TRAINING_SEED_BASE", "MatrixStatic", "matrix_cost", "optimize_matrix_static", "policy_cost"]

#: Seeds of the search (those of ``quadgen optimize-gains``), disjoint from the matrix's 4e9 + i.
TRAINING_SEED_BASE = 1000


@dataclass(frozen=True)
class MatrixStatic:
    """Result of the matrix-wide static search."""

    action: list[float]
    gains: dict[str, float]
    mean_change_pct: float       # mean over cells of (RMSE / manual RMSE - 1), training seeds
    worst_change_pct: float      # the worst cell's change on the training seeds
    evaluations: int             # candidate gain sets flown
    generations: int
    wall_s: float
    seeds: list[int]
    conditions: list[str]
    trajectories: list[str]
    mismatches: list[str]


class _ConditionBatch:
    """One batched flight of a condition holding ``rows`` gain settings x cells x seeds."""

    def __init__(self, params: Params, condition: str, matrix: Matrix, rows: int, backend: str) -> None:
        self.rows = rows
        self.t_count, self.m_count, self.k_count = len(matrix.trajectories), len(matrix.mismatches), len(matrix.seeds)
        per_row = self.t_count * self.m_count * self.k_count
        self.flight = make_flight(params, condition, matrix.trajectories[0], rows * per_row, backend)
        steps = self.flight.episode_steps * self.flight.k_per_agent + 1
        t = np.arange(steps) * self.flight.dt
        tables = []
        for name in matrix.trajectories:
            traj = get_trajectory(name, params.trajectory)
            if int(round(traj.duration / params.agent.period_s)) != self.flight.episode_steps:
                raise ValueError(f"trajectory {name!r} lasts {traj.duration} s, the matrix's first "
                                 f"{self.flight.trajectory.duration} s: one batch needs one duration")
            tables.append(np.asarray(traj.reference_table(t), dtype=float))
        # Vehicle order: row, trajectory, mismatch, seed (row-major).
        per_traj = np.stack(tables, axis=1)                                   # (steps, T, REF)
        table = np.repeat(per_traj, self.m_count * self.k_count, axis=1)       # (steps, T*M*K, REF)
        self.flight.set_reference_table(np.tile(table, (1, rows, 1)))
        plant = mismatch_plants(params, matrix.mismatches, self.k_count)       # (M*K, P)
        self.flight.set_plant(np.tile(plant, (rows * self.t_count, 1)))
        self.seeds = [int(s) for s in matrix.seeds] * (rows * self.t_count * self.m_count)

    def rmse(self, actions: np.ndarray) -> np.ndarray:
        """(rows, T, M) mean-over-seeds RMSE for each row of ``actions`` (rows, 5)."""
        per_row = self.t_count * self.m_count * self.k_count
        n_all = np.repeat(np.asarray(actions, dtype=float), per_row, axis=0)
        log = fly(self.flight, self.seeds, gains=self.flight.gains_for_action(n_all))
        per_vehicle = np.asarray(rmse(log.agent_err.T), dtype=float)
        return per_vehicle.reshape(self.rows, self.t_count, self.m_count, self.k_count).mean(axis=3)


    def rmse_policy(self, policy, guard=None) -> np.ndarray:
        """(T, M) mean-over-seeds RMSE of a policy (one row), through ``guard`` if given (sim.engine.runner.fly)."""
        if self.rows != 1:
            raise ValueError("a policy flies a one-row batch")
        log = fly(self.flight, self.seeds, policy=policy, guard=guard)
        per_vehicle = np.asarray(rmse(log.agent_err.T), dtype=float)
        return per_vehicle.reshape(self.t_count, self.m_count, self.k_count).mean(axis=2)


def policy_cost(params: Params, matrix: Matrix, policy, guard=None, backend: str = "c") -> np.ndarray:
    """(cells,) seed-mean RMSE of a policy in each cell (condition-major), one batched flight per condition."""
    return np.concatenate([_ConditionBatch(params, c, matrix, 1, backend).rmse_policy(policy, guard).reshape(-1)
                           for c in matrix.conditions])


def matrix_cost(params: Params, matrix: Matrix, actions: np.ndarray, backend: str = "c") -> np.ndarray:
    """(len(actions), cells) RMSE of each constant action in each cell (condition-major), seed-mean."""
    actions = np.atleast_2d(np.asarray(actions, dtype=float))
    out = [_ConditionBatch(params, c, matrix, len(actions), backend).rmse(actions).reshape(len(actions), -1)
           for c in matrix.conditions]
    return np.concatenate(out, axis=1)


def optimize_matrix_static(params: Params, matrix: Matrix, popsize: int = 8, max_iter: int = 15,
                           sigma0: float = 0.3, seed: int = 0, x0: Sequence[float] | None = None,
                           backend: str = "c", verbose: bool = True) -> MatrixStatic:
    """CMA-ES on the matrix's mean relative RMSE (module docstring); ``matrix.seeds`` are the search's
    seeds (pass training seeds, e.g. ``matrix.subset(seeds=range(1000, 1002))``)."""
    import cma

    t0 = time.perf_counter()
    batches = [_ConditionBatch(params, c, matrix, popsize, backend) for c in matrix.conditions]
    manual_batches = [_ConditionBatch(params, c, matrix, 1, backend) for c in matrix.conditions]
    manual = np.concatenate([b.rmse(np.zeros((1, layout.N_TUNED))).reshape(-1) for b in manual_batches])

    def cost(xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cells = np.concatenate([b.rmse(xs).reshape(len(xs), -1) for b in batches], axis=1)
        rel = cells / manual - 1.0
        return rel.mean(axis=1), rel.max(axis=1)

    start = np.zeros(layout.N_TUNED) if x0 is None else np.clip(np.asarray(x0, dtype=float), -1.0, 1.0)
    opts = {"bounds": [-1.0, 1.0], "popsize": popsize, "maxiter": max_iter, "seed": seed + 1, "verbose": -9,
            "tolfun": 1e-6}
    es = cma.CMAEvolutionStrategy(start, sigma0, opts)
    best_x, best_f, best_worst, evals = np.zeros(layout.N_TUNED), 0.0, 0.0, 1
    while not es.stop():
        xs = np.clip(np.array(es.ask()), -1.0, 1.0)
        mean_rel, worst_rel = cost(xs)
        evals += len(xs)
        es.tell(list(xs), list(mean_rel))
        i = int(np.argmin(mean_rel))
        if mean_rel[i] < best_f:
            best_x, best_f, best_worst = xs[i].copy(), float(mean_rel[i]), float(worst_rel[i])
        if verbose:
            print(f"  generation {es.countiter:3d}/{max_iter}: best mean change {best_f * 100:+.2f} % vs manual "
                  f"(worst cell {best_worst * 100:+.2f} %), {evals} gain sets, {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr, flush=True)
    flight = batches[0].flight
    gains = flight.gains_for_action(np.tile(best_x, (flight.num_envs, 1)))[0]
    return MatrixStatic(
        action=[float(v) for v in best_x], gains={n: float(gains[i]) for i, n in enumerate(layout.GAINS)},
        mean_change_pct=best_f * 100, worst_change_pct=best_worst * 100, evaluations=evals,
        generations=int(es.countiter), wall_s=time.perf_counter() - t0, seeds=[int(s) for s in matrix.seeds],
        conditions=list(matrix.conditions), trajectories=list(matrix.trajectories),
        mismatches=list(matrix.mismatches),
    )
