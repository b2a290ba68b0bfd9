"""The robustness matrix on a tiny matrix: the batched groups give the flights of one evaluation per
cell, the cells hold exactly the documented keys with the paired statistics, the heat map is written,
and `quadgen robustness` checks its inputs before flying."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadgen.cli import main
from quadgen.rl.evaluate import actor_policy, paired_change
from quadgen.robustness.matrix import FULL, MISMATCHES, SEED_BASE, Matrix, matrix_seeds
from quadgen.robustness.report import CELL_KEYS, heatmap, report
from quadgen.robustness.runner import load_candidate, run_matrix
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.plant_params import scaled_plant
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.metrics import rmse

STATIC = "quadgen/data/static_nominal.toml"


@pytest.fixture(scope="module")
def hop(tmp_path_factory):
    path = tmp_path_factory.mktemp("traj") / "hop.csv"
    path.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n4,1.5,0.5,-1.2,0.4\n6,1.5,0.5,-1.2,0.4\n")
    return str(path)


@pytest.fixture(scope="module")
def tiny(hop):
    return Matrix(conditions=("nominal", "sensor_noise"), trajectories=(hop,),
                  mismatches={m: MISMATCHES[m] for m in ("none", "mass_inertia-15")}, seeds=matrix_seeds(3))


@pytest.fixture(scope="module")
def result(params, tiny):
    candidate = load_candidate(None, params)
    groups = run_matrix(params, tiny, candidate, load_gains(STATIC, params))
    return candidate, groups, report(groups, tiny, candidate, "static_nominal.toml", 1.0)


def test_full_matrix_definition():
    assert FULL.cells == 9 * 4 * 4 and len(FULL.seeds) >= 8 and FULL.seeds[0] == SEED_BASE
    assert {"nominal", "drag_gyro", "wind3", "wind5", "sensor_noise", "gps_walk", "motor_lag25", "motor_lag50",
            "outdoor"} == set(FULL.conditions)
    assert set(FULL.trajectories) == {"paper", "circle_heading", "figure8", "waypoints"}
    assert FULL.mismatches == {"none": (1.0, 1.0), "mass+20": (1.2, 1.0), "inertia+30": (1.0, 1.3),
                               "mass_inertia-15": (0.85, 0.85)}
    # disjoint from training (s * 1_000_003 + j, j < 1_000_003 vehicle-episodes, for config seeds s < 3999),
    # the selection flights (10_000 + i) and optimize-gains (1000 + i)
    assert min(FULL.seeds) >= 3998 * 1_000_003 + 1_000_003 and min(FULL.seeds) > 10_000 + 1000


def test_cells_are_one_evaluation_each(params, tiny, result):
    """Each cell equals its own unbatched flights (one plant, the fused step where it applies)."""
    candidate, groups, res = result
    seeds = list(tiny.seeds)
    for cell in res["cells"]:
        mass, inertia = tiny.mismatches[cell["mismatch"]]
        flight = make_flight(params, cell["condition"], cell["trajectory"], len(seeds), "c",
                             plant=scaled_plant(params, mass, inertia))
        manual = rmse(fly(flight, seeds).agent_err.T)
        static = rmse(fly(flight, seeds, gains=load_gains(STATIC, params)).agent_err.T)
        agent = rmse(fly(flight, seeds, policy=actor_policy(candidate.actor), guard=candidate.guard).agent_err.T)
        assert cell["manual_rmse"] == pytest.approx(np.mean(manual), rel=1e-9)
        assert cell["static_rmse"] == pytest.approx(np.mean(static), rel=1e-9)
        assert cell["agent_rmse"] == pytest.approx(np.mean(agent), rel=1e-6)
        vm = paired_change(np.asarray(agent), np.asarray(manual), "x")
        assert cell["agent_vs_manual_pct"] == pytest.approx(vm["x_mean_pct"], rel=1e-5, abs=1e-6)
        assert cell["agent_vs_manual_sem_pct"] == pytest.approx(vm["x_sem_pct"], rel=1e-4, abs=1e-6)
        assert cell["agent_wins_vs_manual"] == vm["x_wins"]


def test_json_layout(result, tiny):
    candidate, _, res = result
    assert res["agent"] == "default_agent.pt" and res["static"] == "static_nominal.toml"
    assert len(res["cells"]) == 4 and all(tuple(c) == CELL_KEYS for c in res["cells"])
    assert [c["condition"] for c in res["cells"]] == ["nominal", "nominal", "sensor_noise", "sensor_noise"]
    assert all(c["seeds"] == 3 for c in res["cells"]) and res["seed_list"] == list(tiny.seeds)
    assert {"manual_rmse", "agent_vs_manual_pct", "wall_s"} <= set(res["units"])
    s = res["summary"]
    assert s["cells"] == 4 and s["worst_cell"]["agent_vs_manual_pct"] == max(c["agent_vs_manual_pct"]
                                                                              for c in res["cells"])
    mismatched = [c for c in res["cells"] if c["mismatch"] != "none"]
    nominal = [c for c in res["cells"] if c["mismatch"] == "none"]
    assert all(a["manual_rmse"] != b["manual_rmse"] for a, b in zip(mismatched, nominal, strict=True))


def test_heatmap(result, tmp_path):
    path = heatmap(result[2], tmp_path / "map.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_gains_candidate_equal_to_static_is_no_change(params, tiny):
    """The static set as the candidate: agent = static in every cell, change vs static exactly 0."""
    candidate = load_candidate(STATIC, params)
    small = tiny.subset(conditions=["nominal"], mismatches=["none"], seeds=matrix_seeds(2))
    res = report(run_matrix(params, small, candidate, load_gains(STATIC, params)), small, candidate, "s", 0.0)
    (cell,) = res["cells"]
    assert res["agent_kind"] == "gains" and cell["agent_rmse"] == cell["static_rmse"]
    assert cell["agent_vs_static_pct"] == 0.0 and cell["agent_vs_static_sem_pct"] == 0.0


def test_cli_quick_subset(hop, tmp_path, capsys):
    out = tmp_path / "rob"
    rc = main(["robustness", "--quick", "--trajectories", hop, "--conditions", "nominal", "--mismatches", "none",
               "--out", str(out), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert len(res["cells"]) == 1 and res["cells"][0]["seeds"] == 2
    assert json.loads((out / "robustness.json").read_text())["cells"] == res["cells"]
    assert (out / "robustness.png").stat().st_size > 0


@pytest.mark.parametrize(("args", "match"), [
    (["--mismatches", "mass+99"], "unknown mismatch 'mass+99'"),
    (["--conditions", "storm"], "unknown scenario 'storm'"),
    (["--trajectories", "spiral"], "unknown trajectory 'spiral'"),
    (["missing.pt"], "missing.pt"),
    (["--static", "nothing.toml"], "nothing.toml"),
])
def test_cli_bad_inputs(args, match, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(["robustness", "--quick", *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and match in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
