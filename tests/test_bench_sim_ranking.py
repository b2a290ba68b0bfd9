"""bench/sim_ranking.py's model of stock PX4 and its agreement count: the rate gains through PX4's own
control-allocation normalisation (computed here from the allocator's geometry as
ControlAllocationPseudoInverse does), and concordant pairs counted as stated."""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.model.params import DEPLOYED, load_controller
from quadgen.px4.vehicle import stock_allocation
from tests.bench_loader import bench_module

sr = bench_module("sim_ranking")


def _px4_unit_torques(alloc: dict[str, float]) -> tuple[float, float]:
    """Roll and yaw torque (N m) of PX4's normalised torque setpoint 1 for rotors CA_ROTORi_* (thrust
    along -z, KM the yaw moment ratio): B from the geometry, mix = pinv(B), roll and pitch columns scaled
    by sqrt(|col|^2 / (nonzero / 2)), yaw by its column's largest entry."""
    n = int(alloc["CA_ROTOR_COUNT"])
    b = np.zeros((3, n))
    for i in range(n):
        px, py, ct, km = (alloc[f"CA_ROTOR{i}_{k}"] for k in ("PX", "PY", "CT", "KM"))
        force = np.array([0.0, 0.0, -ct])
        b[:, i] = np.cross([px, py, 0.0], force) + np.array([0.0, 0.0, -km * ct])
    mix = np.linalg.pinv(b)
    scale_rp = max(np.sqrt(np.sum(mix[:, j] ** 2) / (np.count_nonzero(np.abs(mix[:, j]) > 1e-3) / 2)) for j in (0, 1))
    u_roll = mix[:, 0] / scale_rp
    u_yaw = mix[:, 2] / mix[:, 2].max()
    return abs((b @ u_roll)[0]), abs((b @ u_yaw)[2])


def test_stock_like_rate_gains_follow_px4s_allocation() -> None:
    model = load_controller(DEPLOYED)
    v = model.vehicle
    roll, yaw = _px4_unit_torques(stock_allocation(model))
    assert roll == pytest.approx(2 * v.l * v.Tmax, rel=1e-9) and yaw == pytest.approx(4 * v.cD_cL * v.Tmax, rel=1e-9)
    g = sr.stock_like(model).gains
    d = sr.PX4_DEFAULTS
    assert g.kP2_att == pytest.approx(d["MC_ROLLRATE_P"] * roll / v.Ixx)
    assert g.kD_att == pytest.approx(d["MC_ROLLRATE_D"] * roll / v.Ixx)
    assert g.kP2_psi == pytest.approx(d["MC_YAWRATE_P"] * yaw / v.Izz)
    assert (g.kP1_xy, g.kP2_xy, g.kI_xy, g.kP1_z, g.kP2_z, g.kI_z) == (0.95, 1.8, 0.4, 1.0, 4.0, 2.0)
    assert sr.stock_like(model).controller.brake_acc_xy_mps2 >= 1e3      # PX4's Offboard has no braking limit


def test_agreement_counts_concordant_pairs() -> None:
    cells = [{"sih_position_rmse_m": {"stock": 0.4, "quadgen_static": 0.2, "quadgen_agent": 0.1},
              "x_position_rmse_m": {"stock": 0.3, "quadgen_static": 0.05, "quadgen_agent": 0.06}}]
    got = sr.agreement(cells, "x")
    assert got["pairs"] == 3 and got["concordant_share"] == round(2 / 3, 3)
    assert got["by_pair"]["quadgen_static vs quadgen_agent"] == {"concordant": 0, "of": 1}


def test_the_shipped_estimator_scenario_is_the_records() -> None:
    """quadgen/data/scenarios/sih_estimator.toml holds the estimate errors of the PX4 record's runs (a
    re-flown matrix that moves them leaves it stale: bench/sim_ranking.py --write-scenario)."""
    from quadgen.sim.conditions.scenarios import get_scenario

    errors = sr.estimator_errors(sr.RESULTS / "px4_vs_stock_runs")
    assert get_scenario(sr.SIH_SCENARIO) == sr.sih_scenario(errors)
    assert sr.SCENARIO_FILE.is_file() and errors["pos_m"][2] > errors["pos_m"][0] > 0
