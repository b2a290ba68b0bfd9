"""`quadgen log` metrics on a synthetic log whose errors are known by construction."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadgen.cli import main
from quadgen.logs.reader import open_log
from quadgen.logs.report import analyse_log
from quadgen.logs.segments import Window
from quadgen.model import build
from quadgen.sim.engine.attitude import euler_zyx_to_quat
from quadgen.sim.reference.trajectories import CsvTrajectory
from tests import ulog_synth as S
from tests.ulog_writer import write_ulog

ROLL, ROLL_ERR, YAW = 0.1, 0.02, 3.1  # the yaw reference sits across +-pi from the estimate
P, P_REF = np.array([1.0, 2.0, -3.0]), np.array([1.0, 2.0, -3.5])


def _log(path, sat_share: float = 0.25):
    """20 s: armed 2-18 s, airborne 4-16 s; roll error 0.02 rad, yaw error 2*(pi-3.1) wrapped to 0.083,
    position error 0.5 m; motor 3 at full thrust during the first quarter of the airborne time."""
    t = np.arange(0.0, 20.0, 0.01)
    n = t.size
    eta = np.column_stack([np.full(n, ROLL), np.zeros(n), np.full(n, YAW)])
    eta_r = np.column_stack([np.full(n, ROLL + ROLL_ERR), np.zeros(n), np.full(n, -YAW)])
    u = np.full((n, 4), 0.5)
    u[(t >= 4.0) & (t < 4.0 + 12.0 * sat_share), 2] = 1.0
    states = np.array([0.0, 2.0, 4.0, 16.0, 18.0])
    topics = [
        S.attitude(t, euler_zyx_to_quat(eta)), S.attitude_setpoint(t[::5], euler_zyx_to_quat(eta_r[::5])),
        S.local_position(t, np.tile(P, (n, 1)), np.zeros((n, 3))),
        S.trajectory_setpoint(t[::10], np.tile(P_REF, (n // 10, 1)), np.full(n // 10, 0.5)),
        S.motors(t, u), S.armed(states, np.array([0, 1, 1, 1, 0])), S.land_detected(states, np.array([1, 1, 0, 1, 1])),
    ]
    return write_ulog(path, topics, params={"MAV_TYPE": 2})


def test_known_errors(tmp_path, params):
    log = open_log(_log(tmp_path / "f.ulg"))
    report, _ = analyse_log(log, Window(), params)
    assert report["segments"]["airborne"] == [{"start_s": 4.0, "end_s": 16.0, "duration_s": 12.0}]
    assert report["segments"]["armed_s"] == pytest.approx(16.0)
    a = report["attitude"]
    yaw_err = 2 * (np.pi - YAW)
    norm = np.hypot(ROLL_ERR, yaw_err)
    assert a["n_steps"] == 241 and a["steps_left_out"] == 0  # 4.00, 4.05, ..., 16.00 s
    assert a["rmse"] == pytest.approx(norm, rel=1e-5)
    assert a["rmse_axes"] == pytest.approx([ROLL_ERR, 0.0, yaw_err], abs=1e-5)
    assert a["bin_counts"] == [241, 0, 0, 0, 0, 0]  # 0.085 rad: the worst bin of eq (26)
    assert a["reward_sum"] == -25 * 241
    p = report["position"]
    assert p["rmse_m"] == pytest.approx(0.5, rel=1e-6) and p["rmse_horizontal_m"] == pytest.approx(0.0, abs=1e-6)
    m = report["motors"]
    assert m["share_upper"] == pytest.approx(0.25, abs=0.01) and m["share_lower"] == 0.0
    assert m["share_upper_per_motor"][2] == m["share_upper"] and m["share_upper_per_motor"][0] == 0.0
    # --from/--to: a window in the saturated quarter only.
    report, _ = analyse_log(log, Window(5.0, 6.0), params)
    assert report["motors"]["share_upper"] == 1.0 and report["attitude"]["n_steps"] == 21


def test_reward_agrees_with_the_registry(params):
    err = np.array([0.0, 1e-4, 2e-4, 5e-4, 1e-3, 0.01, 0.04, 0.5])
    r = np.asarray(build(params)["reward"].map(err.size)(err.reshape(1, -1))).ravel()
    from quadgen.sim.scoring.metrics import reward_sum

    assert r.sum() == reward_sum(err)


def test_log_json_is_strict_and_has_units(tmp_path, capsys):
    path = _log(tmp_path / "f.ulg")
    out = tmp_path / "out"
    assert main(["log", str(path), "--json", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    report = json.loads(text)  # strict: json.loads refuses NaN only via parse_constant
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert report["units"]["rmse"] == "rad" and report["units"]["rmse_m"] == "m"
    assert sorted(p.name for p in out.iterdir()) == ["error_norm.png", "position.png", "reference.csv"]
    traj = CsvTrajectory.from_file(out / "reference.csv")
    # The reference starts at the origin (the position at arming) and holds the 0.5 m offset in z.
    r = traj.reference(np.array([0.0, 5.0]))
    np.testing.assert_allclose(r[:, 0:3], [[0.0, 0.0, -0.5], [0.0, 0.0, -0.5]], atol=1e-6)
    assert traj.duration == pytest.approx(16.0)


def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys):
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"\x00" * 64)
    assert main(["log", str(junk)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a ULog file" in err
    path = _log(tmp_path / "f.ulg")
    assert main(["log", str(path), "--from", "30", "--to", "40"]) == 2
    assert "holds no data" in capsys.readouterr().err
    # No airborne time in the window: one line, nothing written.
    out = tmp_path / "none"
    assert main(["log", str(path), "--to", "3.0", "--out", str(out)]) == 2
    assert "no airborne segment" in capsys.readouterr().err and not out.exists()
