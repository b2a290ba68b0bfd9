"""`quadgen identify` on a log of quadgen's own closed loop: a vehicle, motor lag and drag known exactly.

The flight is the generated simulator's closed loop (controller on noisy measurements, first-order
motor lag, linear drag) logged the way PX4 logs at the control rate; the fit must give back the
plant it was flown with, and write a parameter file that the rest of quadgen reads.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from quadgen.cli import main
from quadgen.logs.errors import LogError
from quadgen.logs.identify import lagged
from quadgen.logs.identify_report import identify_log
from quadgen.logs.segments import Window
from quadgen.model.params import load_params, params_from_dict
from tests import ulog_synth as S
from tests.ulog_writer import write_ulog

TAU, DRAG_XY, DRAG_Z = 0.04, 0.3, 0.1


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory):
    # 200 Hz keeps the test short; the vehicle is the paper's.
    params = params_from_dict({"controller": {"rate_hz": 200.0}})
    flight = S.closed_loop_flight(params, TAU, DRAG_XY, DRAG_Z, seed=3, seconds=30.0)
    path = tmp_path_factory.mktemp("identify") / "closed_loop.ulg"
    S.write_closed_loop_log(path, flight, {"MAV_TYPE": 2, "CA_ROTOR_COUNT": 4})
    return path, params


def test_recovers_the_plant(flight_log, tmp_path, capsys):
    path, params = flight_log
    v = params.vehicle
    arm = v.l * math.sqrt(0.5)
    out = tmp_path / "fitted.toml"
    assert main(["identify", str(path), "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    fit = {k: f["value"] for k, f in r["fit"].items()}
    assert fit["hover_ratio"] == pytest.approx(v.m * v.g / (4 * v.Tmax), rel=0.01)
    assert fit["motor_tau_s"] == pytest.approx(TAU, rel=0.1)
    assert fit["roll_inertia_ratio"] == pytest.approx(v.Ixx / (arm * v.Tmax), rel=0.03)
    assert fit["pitch_inertia_ratio"] == pytest.approx(v.Iyy / (arm * v.Tmax), rel=0.03)
    assert fit["yaw_inertia_ratio"] == pytest.approx(v.Izz / (v.cD_cL * v.Tmax), rel=0.05)
    assert fit["drag_xy"] == pytest.approx(DRAG_XY, rel=0.1)
    assert all(r["fit"][k]["sigma"] > 0 for k in fit)
    assert min(r["r2"]["p"], r["r2"]["q"]) > 0.9
    # The parameter file: the shipped parameters with the fitted vehicle, read back by load_params.
    fitted = load_params(out)
    assert fitted.vehicle.Tmax == pytest.approx(v.Tmax, rel=0.01)
    assert fitted.vehicle.Ixx == pytest.approx(v.Ixx, rel=0.04)
    assert fitted.vehicle.Izz == pytest.approx(v.Izz, rel=0.06)
    assert fitted.vehicle.m == v.m and fitted.gains == load_params().gains
    assert "motor_tau_s" in out.read_text().split("\n\n")[0]  # the fit's comments head the file
    gen = subprocess.run([sys.executable, "-m", "quadgen.codegen", "--params", str(out), "--out", str(tmp_path / "g")],
                         capture_output=True, text=True)
    assert gen.returncode == 0, gen.stderr


def test_a_wrong_motor_order_is_refused(tmp_path):
    # The parameters say rotor 1 sits rear right: not PX4's Quad X order, so not quadgen's mixer.
    t = np.arange(0, 2.0, 0.01)
    path = write_ulog(tmp_path / "bad.ulg", [S.motors(t, np.full((t.size, 4), 0.4))],
                      params={"MAV_TYPE": 2, "CA_ROTOR0_PX": -0.15, "CA_ROTOR0_PY": 0.15})
    with pytest.raises(LogError, match="not PX4's Quad X motor order"):
        identify_log(path, Window(), load_params())


def test_missing_topics_are_listed(tmp_path):
    t = np.arange(0, 2.0, 0.01)
    path = write_ulog(tmp_path / "m.ulg", [S.motors(t, np.full((t.size, 4), 0.4))], params={"MAV_TYPE": 2})
    with pytest.raises(LogError) as exc:
        identify_log(path, Window(), load_params())
    msg = str(exc.value)
    for topic in ("sensor_combined", "vehicle_attitude", "vehicle_local_position", "vehicle_land_detected"):
        assert topic in msg


def test_lag_filter_is_the_exact_first_order_response():
    dt, tau = 0.004, 0.05
    u = np.zeros((500, 1))
    u[10:] = 1.0
    y = lagged(u, dt, tau, 0.0)
    k = np.arange(500) - 9  # y_k after k - 9 steps of the unit command
    expect = np.where(k > 0, 1 - np.exp(-k * dt / tau), 0.0)
    np.testing.assert_allclose(y[:, 0], expect, atol=1e-12)
    shifted = lagged(u, dt, tau, 2.5 * dt)
    np.testing.assert_allclose(shifted[20:-3, 0], 0.5 * (y[17:-6, 0] + y[18:-5, 0]), atol=1e-12)
