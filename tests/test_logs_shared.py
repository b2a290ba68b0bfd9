"""The three log commands on two real PX4 logs nobody in this project made (pyulog's test data).

``sample_px4_events.ulg``: PX4 SITL multicopter, take-off, loiter, return (modern topic set).
``sample_log_small.ulg``: real hardware VTOL with the older topic set (no actuator_motors, no
trajectory_setpoint), which must get partial analysis and clear, specific refusals.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from quadgen.cli import main

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "ulog"
EVENTS = SHARED / "sample_px4_events.ulg"
SMALL = SHARED / "sample_log_small.ulg"

pytestmark = pytest.mark.skipif(not (EVENTS.is_file() and SMALL.is_file()),
                                reason="the shared PX4 sample logs (../shared/ulog) are not present")


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))


def test_log_on_the_sitl_flight(tmp_path, capsys):
    out = tmp_path / "log"
    assert main(["log", str(EVENTS), "--json", "--out", str(out)]) == 0
    r = _json(capsys)
    assert r["log"]["vehicle"].startswith("quadrotor")
    (air,) = r["segments"]["airborne"]  # one flight: take-off at ~16.7 s, touchdown at ~28 s
    assert 15.0 < air["start_s"] < 18.0 and 26.0 < air["end_s"] < 30.0
    a = r["attitude"]
    assert a["available"] and 0 < a["rmse"] < 0.05 and a["max_err"] >= a["rmse"]
    assert sum(a["bin_counts"]) == a["n_steps"] > 200
    assert a["sources"]["reference"] == "vehicle_attitude_setpoint.q_d"
    assert r["position"]["available"] and 0 < r["position"]["rmse_m"] < 2.0
    assert r["position"]["reference"] == "trajectory_setpoint"
    m = r["motors"]
    assert m["available"] and m["motors"] == 4 and 0.0 <= m["share_any"] <= 1.0
    files = sorted(p.name for p in out.iterdir())
    assert files == ["error_norm.png", "position.png", "reference.csv"]
    # The extracted reference flies in `quadgen simulate`.
    assert main(["simulate", "--trajectory", str(out / "reference.csv"), "--json"]) == 0
    sim = _json(capsys)
    assert 0 < sim["rmse"] < 0.1


def test_replay_on_the_sitl_flight(tmp_path, capsys):
    out = tmp_path / "replay"
    assert main(["replay", str(EVENTS), "--json", "--out", str(out)]) == 0
    r = _json(capsys)
    assert r["log"]["rmse"] > 0 and r["simulation"]["rmse"] > 0
    assert r["simulation"]["position_rmse_m"] is not None and r["steps"] > 200
    assert sorted(p.name for p in out.iterdir()) == ["replay_error_norm.png", "replay_position.png"]


def test_identify_refuses_a_default_rate_log(capsys):
    assert main(["identify", str(EVENTS)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "actuator_motors at 10.0 Hz" in err and "SDLOG_PROFILE" in err


def test_old_vtol_log_gets_partial_analysis_and_clear_refusals(tmp_path, capsys):
    assert main(["log", str(SMALL), "--json"]) == 0
    r = _json(capsys)
    assert r["log"]["mav_type"] == 22
    assert r["attitude"]["available"]  # vehicle_attitude and its setpoint exist in the old set too
    assert not r["position"]["available"] and "trajectory_setpoint" in r["position"]["reason"]
    assert "older PX4 topic set" in r["position"]["reason"]
    assert not r["motors"]["available"] and "actuator_motors" in r["motors"]["reason"]
    assert "VTOL" in r["motors"]["reason"]
    assert not r["reference"]["available"]
    assert main(["identify", str(SMALL)]) == 2
    assert "VTOL" in capsys.readouterr().err
    assert main(["replay", str(SMALL)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trajectory_setpoint" in err


def test_replay_with_an_agent_checkpoint(capsys):
    import quadgen

    agent = Path(quadgen.__file__).resolve().parent / "data" / "default_agent.pt"
    assert main(["replay", str(EVENTS), str(agent), "--json"]) == 0
    r = _json(capsys)
    assert r["controller"].startswith("the agent") and r["simulation"]["rmse"] > 0
    assert main(["replay", str(EVENTS), str(agent), "--gains", "manual"]) == 2
    assert "either a CHECKPOINT or --gains" in capsys.readouterr().err
