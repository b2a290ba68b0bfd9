"""The matrix-wide static optimum (quadgen/robustness/static_opt.py) on a tiny matrix: one batched flight
per condition gives, cell by cell, the RMSE of separate evaluations; CMA-ES improves on the manual gains
and reports the cost it optimised."""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.model import layout
from quadgen.robustness.matrix import MISMATCHES, Matrix
from quadgen.robustness.static_opt import matrix_cost, optimize_matrix_static
from quadgen.sim.conditions.plant_params import scaled_plant
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.metrics import rmse


@pytest.fixture(scope="module")
def hops(tmp_path_factory):
    folder = tmp_path_factory.mktemp("traj")
    a, b = folder / "hop_a.csv", folder / "hop_b.csv"
    a.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n4,1.5,0.5,-1.2,0.4\n6,1.5,0.5,-1.2,0.4\n")
    b.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1.5,0\n4,-1,1,-1.5,-0.8\n6,-1,1,-1.5,-0.8\n")
    return str(a), str(b)


@pytest.fixture(scope="module")
def tiny(hops):
    return Matrix(conditions=("nominal", "sensor_noise"), trajectories=hops,
                  mismatches={m: MISMATCHES[m] for m in ("none", "mass+20")}, seeds=(1000, 1001))


def test_matrix_cost_is_the_cells_flights(params, tiny):
    """The batched cost equals each cell flown on its own (same seeds, same plant), to 1e-12."""
    actions = np.array([[0.0] * 5, [0.5, -0.3, 0.2, 0.1, -0.4]])
    cost = matrix_cost(params, tiny, actions)
    assert cost.shape == (2, tiny.cells)
    col = 0
    for condition in tiny.conditions:
        for trajectory in tiny.trajectories:
            for mass, inertia in tiny.mismatches.values():
                plant = scaled_plant(params, mass, inertia)
                flight = make_flight(params, condition, trajectory, len(tiny.seeds), "c", plant=plant)
                for row, n in enumerate(actions):
                    gains = flight.gains_for_action(np.tile(n, (len(tiny.seeds), 1)))
                    log = fly(flight, list(tiny.seeds), gains=gains)
                    assert cost[row, col] == pytest.approx(float(np.mean(rmse(log.agent_err.T))), rel=1e-12)
                col += 1


def test_cma_es_improves_on_manual(params, tiny):
    res = optimize_matrix_static(params, tiny, popsize=4, max_iter=3, verbose=False)
    assert res.mean_change_pct < 0.0 and res.worst_change_pct >= res.mean_change_pct
    assert len(res.action) == layout.N_TUNED and all(-1.0 <= v <= 1.0 for v in res.action)
    # The reported cost is the mean relative change of the returned action on the search's seeds.
    cost = matrix_cost(params, tiny, np.array([res.action, [0.0] * 5]))
    rel = cost[0] / cost[1] - 1.0
    assert res.mean_change_pct == pytest.approx(rel.mean() * 100, rel=1e-9)
    assert res.worst_change_pct == pytest.approx(rel.max() * 100, rel=1e-9)
    assert res.evaluations == 1 + 4 * res.generations
