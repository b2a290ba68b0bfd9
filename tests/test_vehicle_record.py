"""The committed record of the vehicle pipeline on SIH vehicles (bench/results/vehicle_pipeline.json,
bench/vehicle_pipeline.py, docs/vehicle.md) holds what docs/vehicle.md says of it: the fields of the
schema, the identification within its targets, and quadgen as the pipeline leaves it below both
stocks in every cell, every run landed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

RECORD = Path(__file__).resolve().parent.parent / "bench" / "results" / "vehicle_pipeline.json"
QUADGEN = ("quadgen_static", "quadgen_agent")
STOCKS = ("stock", "stock_autotune")


@pytest.fixture(scope="module")
def vehicles() -> list[dict]:
    return json.loads(RECORD.read_text())["vehicles"]


def test_the_record_has_the_schema(vehicles: list[dict]) -> None:
    assert len(vehicles) >= 3
    for v in vehicles:
        assert {"name", "sih", "identified", "identified_error_pct", "pipeline_wall_s", "stages", "cells"} <= set(v)
        assert all({"name", "wall_s"} <= set(s) for s in v["stages"])
        assert {c["controller"] for c in v["cells"]} >= {*QUADGEN, *STOCKS}
        for c in v["cells"]:
            assert {"mission", "vehicle", "controller", "runs", "lost_control_runs", "landed_and_disarmed_runs",
                    "position_rmse_m", "position_rmse_truth_m", "time_to_0p3m_s", "att_err_rmse_rad",
                    "max_tilt_deg", "saturated_share"} <= set(c)


def test_identified_within_the_targets(vehicles: list[dict]) -> None:
    """Within 10 %, the motor lag within 20 % (a field the vehicle lacks, e.g. no drag, is None)."""
    for v in vehicles:
        for field, err in v["identified_error_pct"].items():
            if err is not None:
                assert abs(err) <= (20.0 if field == "motor_tau_s" else 10.0), (v["name"], field, err)


def test_quadgen_below_both_stocks_in_every_cell(vehicles: list[dict]) -> None:
    for v in vehicles:
        for mission in {c["mission"] for c in v["cells"]}:
            cells = {c["controller"]: c for c in v["cells"] if c["mission"] == mission}
            best_stock = min(cells[s]["position_rmse_m"] for s in STOCKS if s in cells)
            for name in QUADGEN:
                c = cells[name]
                assert c["runs"] == 3 and c["lost_control_runs"] == 0 and c["landed_and_disarmed_runs"] == c["runs"]
                assert c["position_rmse_m"] <= best_stock, (v["name"], mission, name)


def test_the_pipeline_fits_its_time(vehicles: list[dict]) -> None:
    """From the log to the SITL module in at most 15 min where its stages' times are known."""
    known = [v["pipeline_wall_s"] for v in vehicles if v["pipeline_wall_s"] is not None]
    assert known and all(t <= 900.0 for t in known)
