"""The motor law (quadgen/model/motor.py, docs/spec.md eqs M1-M3): one symbolic home, every backend.

The discrete law is the exact zero-order-hold response of the continuous one (checked against the
closed form and the matrix exponential, not against itself); every backend prints it; the simulator,
the two-call plant-mismatch step, the linearisation and the identification use it; the vehicle
carries the time constant, which a scenario and a plant file override in that order; and no other
motor-lag formula is left in quadgen/, templates/ or px4_app/.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import linalg

from quadgen.analysis.linearize import continuous_plant
from quadgen.analysis.trim import MOTOR_STATE, trim_point
from quadgen.cli import main
from quadgen.logs.identify import lagged
from quadgen.model import build, layout
from quadgen.model.motor import (
    MOTOR_FUNCTIONS,
    functions,
    motor_lag_factor,
    rate_jacobians,
    step_coefficients,
)
from quadgen.model.params import ParamsError, params_from_dict
from quadgen.sim.conditions.plant_params import plant_from_dict
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.reference.trajectories import CircuitTrajectory

ROOT = Path(__file__).resolve().parents[1]
DT = 0.0025
SHORT = CircuitTrajectory(takeoff_s=1.0, hover1_s=0.5, circle_s=2.0, hover2_s=0.5, landing_s=1.0,
                          altitude_m=1.0, radius_m=1.0)


@pytest.mark.parametrize("tau", [0.005, 0.025, 0.05, 0.3])
def test_the_discrete_law_is_the_exact_response_of_the_continuous_one(tau):
    """Eq (M3) with eq (M2), iterated k periods from rest under a unit command, is 1 - exp(-k dt / tau)
    (the solution of eq M1); 1 - lag is the matrix exponential of eq (M1)'s Jacobian over dt."""
    f = functions()
    lag = float(f["motor_lag_factor"](tau, DT))
    t = np.zeros(4)
    for k in range(1, 401):
        t = np.asarray(f["motor_step"](t, np.ones(4), lag)).ravel()
        assert t == pytest.approx(np.full(4, 1.0 - math.exp(-k * DT / tau)), abs=1e-13)
    a_m, b_m = rate_jacobians(tau)
    np.testing.assert_array_equal(a_m, -np.eye(4) / tau)
    np.testing.assert_array_equal(b_m, np.eye(4) / tau)
    np.testing.assert_allclose(linalg.expm(a_m * DT), (1.0 - lag) * np.eye(4), rtol=1e-14, atol=1e-16)
    assert step_coefficients(lag) == (1.0 - lag, lag)


def test_the_factor_without_lag_and_its_checks():
    assert float(functions()["motor_lag_factor"](0.0, DT)) == 1.0
    np.testing.assert_array_equal(motor_lag_factor(DT, np.array([[0.0, 0.0]])), [[1.0, 1.0]])
    # The simulator's factor is the registry's, bit for bit (libm expm1 through CasADi).
    taus = np.concatenate([[0.0, 0.025, 0.05, 0.04], np.random.default_rng(0).uniform(0, 0.3, 1000)])
    ref = [-math.expm1(-DT / t) if t > 0 else 1.0 for t in taus]
    assert motor_lag_factor(DT, taus).tolist() == ref
    for bad in (-0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="motor time constant"):
            motor_lag_factor(DT, bad)
    with pytest.raises(ValueError, match="period"):
        motor_lag_factor(0.0, 0.05)
    with pytest.raises(ValueError, match="no motor state"):
        rate_jacobians(0.0)


def test_the_registry_holds_the_law_and_every_backend_prints_it(params):
    reg = build(params, parametric=True)
    assert all(reg[name] is functions()[name] for name in MOTOR_FUNCTIONS)
    manifest = json.loads((ROOT / "generated" / "manifest.json").read_text())
    entries = {f["name"]: f for f in manifest["functions"]}
    assert all(entries[name]["backends"] == ["python", "host"] and not entries[name]["parametric"]
               for name in MOTOR_FUNCTIONS)
    rng = np.random.default_rng(5)
    n = 64
    t, cmd = rng.uniform(0, 8, (n, 4)), rng.uniform(0, 8, (n, 4))
    tau = np.where(rng.uniform(size=(n, 1)) < 0.2, 0.0, rng.uniform(1e-3, 0.5, (n, 1)))
    lag = rng.uniform(0, 1, (n, 1))
    ref = load_backend("casadi", params)
    args = {"motor_step": (t, cmd, lag), "motor_lag_factor": (tau, np.full((n, 1), DT)),
            "motor_rate": (t, cmd, np.maximum(tau, 1e-3))}
    for backend in ("c", "numpy"):
        be = load_backend(backend, params)
        for name, a in args.items():
            want, got = ref.call(name, *a)[0], be.call(name, *a)[0]
            if backend == "c":      # same libm, no FMA: bit for bit
                np.testing.assert_array_equal(got, want, err_msg=name)
            else:                   # NumPy's expm1 may differ from libm's in the last bit
                np.testing.assert_allclose(got, want, rtol=4e-16, atol=0, err_msg=name)
    assert np.all(ref.call("motor_lag_factor", tau, np.full((n, 1), DT))[0][tau == 0] == 1.0)


def test_closed_loop_step_applies_the_law(params):
    """The fused step's motors_next is motor_step of its own command (C backend, bit for bit)."""
    rng = np.random.default_rng(2)
    n = 32
    be = load_backend("c", params)
    x = np.zeros((n, 12))
    x[:, 2] = -2.0
    x[:, 6:9] = rng.uniform(-0.2, 0.2, (n, 3))
    motors = rng.uniform(1, 5, (n, 4))
    lag = rng.uniform(0.01, 1, (n, 1))
    ref = np.tile([0.3, -0.2, -2.1, 0.1], (n, 1))
    out = be.closed_loop_step(x, motors, np.zeros((n, layout.N_CTRL)), ref, np.tile(params.gains.to_vector(), (n, 1)),
                              np.zeros((n, layout.N_DIST)), np.zeros((n, 12)), lag)
    np.testing.assert_array_equal(out[1], be.motor_step(motors, out[3], lag))


def test_the_vehicle_carries_the_time_constant():
    assert params_from_dict({}).vehicle.motor_tau_s == 0.0
    assert params_from_dict({"vehicle": {"motor_tau_s": 0.05}}).vehicle.motor_tau_s == 0.05
    for bad, what in ((-0.01, "must be in"), (11.0, "must be in"), ("fast", "must be a number")):
        with pytest.raises(ParamsError, match="'vehicle.motor_tau_s'") as exc:
            params_from_dict({"vehicle": {"motor_tau_s": bad}})
        assert what in str(exc.value) and "\n" not in str(exc.value)


def _x(params, scenario, plant=None) -> np.ndarray:
    return fly(make_flight(params, scenario, SHORT, 1, "c", plant=plant), [0]).x


def test_vehicle_scenario_and_plant_file_in_that_order(params):
    """The vehicle's motor_tau_s flies where the scenario sets none; a scenario's replaces it; a plant
    file's [plant] motor_tau_s replaces both; its [vehicle] motor_tau_s is the plant vehicle's own."""
    lagged_vehicle = params_from_dict({"vehicle": {"motor_tau_s": 0.05}})
    with_lag = _x(params, "motor_lag50")
    assert not np.array_equal(with_lag, _x(params, "nominal"))
    np.testing.assert_array_equal(_x(lagged_vehicle, "nominal"), with_lag)
    np.testing.assert_array_equal(_x(lagged_vehicle, "motor_lag"), _x(params, "motor_lag"))
    forty = _x(params, get_scenario("nominal").replace(motor_tau_s=0.04))
    for table in ({"vehicle": {"motor_tau_s": 0.04}}, {"plant": {"motor_tau_s": 0.04}}):
        np.testing.assert_array_equal(_x(params, "nominal", plant_from_dict(table, params)), forty)
    np.testing.assert_array_equal(_x(params, "motor_lag50", plant_from_dict({"plant": {"motor_tau_s": 0.04}},
                                                                             params)), forty)
    np.testing.assert_array_equal(_x(params, "motor_lag50", plant_from_dict({"vehicle": {"motor_tau_s": 0.04}},
                                                                             params)), with_lag)


def test_the_plant_mismatch_step_uses_the_law(params):
    """A heavier plant with a lag: the Python two-call loop and the C flight loop (both through the
    generated motor_step) fly the same flight bit for bit."""
    plant = plant_from_dict({"vehicle": {"m": 1.3}, "plant": {"motor_tau_s": 0.04}}, params)
    logs = []
    for loop in ("python", "auto"):
        flight = make_flight(params, "nominal", SHORT, 5, "c", plant=plant)
        flight.loop = loop
        assert flight.mismatch
        logs.append(fly(flight, list(range(5))).x)
    np.testing.assert_array_equal(logs[0], logs[1])


def test_linearize_takes_the_vehicles_time_constant(tmp_path, capsys):
    path = tmp_path / "lagged.toml"
    path.write_text("[vehicle]\nmotor_tau_s = 0.05\n")
    reports = []
    for argv in (["--params", str(path)], ["--motor-tau", "0.05"]):
        assert main(["linearize", "--no-tau-search", "--json", *argv]) == 0
        reports.append(json.loads(capsys.readouterr().out))
    assert reports[0]["motor_tau_s"] == 0.05 and reports[0]["modes"] == reports[1]["modes"]
    assert reports[0]["spectral_radius"] == reports[1]["spectral_radius"]


def test_the_continuous_motor_block_is_the_laws_jacobian(params):
    tp = trim_point("hover", params, motor_tau_s=0.05)
    plant = continuous_plant(tp, params)
    m = slice(12, 12 + len(MOTOR_STATE))
    a_m, b_m = rate_jacobians(0.05)
    np.testing.assert_array_equal(plant.A[m, m], a_m)
    np.testing.assert_array_equal(plant.B[m, :], b_m)


def test_identifys_filter_is_the_law():
    """``lagged`` (one filter over the log) equals motor_step iterated from rest at the first command."""
    rng = np.random.default_rng(1)
    u = rng.uniform(0, 1, (300, 4))
    dt, tau = 0.004, 0.03
    lag = float(motor_lag_factor(dt, tau))
    y, t = np.empty_like(u), u[0].copy()
    for k in range(u.shape[0]):
        t = np.asarray(functions()["motor_step"](t, u[k], lag)).ravel()
        y[k] = t
    np.testing.assert_allclose(lagged(u, dt, tau, 0.0), y, rtol=0, atol=1e-15)


#: A motor-lag formula: the factor's exponential, the lag times a difference, eq (M1)'s 1/tau.
_FORMULA = re.compile(r"expm1\(\s*-+\s*\(?\s*dt|exp\(\s*-\s*dt\s*/|\blag(\w*|\[[^\]]*\])\s*\*\s*\(|/\s*tau\b"
                      r"|dt\s*/\s*\w*TAU\w*\s*\(")
#: The five places the law was written before it had a home (each must be caught).
_OLD = (
    'motors_next = motors + lag * (meas["T"] - motors)',                                # model/functions.py
    "motors_next = motors + lag * (thrust - motors)",                                   # sim/engine/flight.py
    "m[l * QG_NM + j] = m[l * QG_NM + j] + lag[(size_t)l * slag] * (T[l * QG_NM + j] - m[l * QG_NM + j]);",
    'motors = motors + lag[0, 0] * (out["T"] - motors)',                                # deploy/sitl.py
    "a_c = np.block([[a_c, b_c], [np.zeros((nm, layout.N_STATE)), -np.eye(nm) / tau]])",  # analysis/linearize.py
    "a = -math.expm1(-dt / tau)",                                                       # logs/identify.py
    "return np.where(tau > 0, -np.expm1(-dt / safe), 1.0)",                             # sim/conditions/disturbances.py
)
#: Where a formula may stand: the law itself, and (described, not computed) PX4 SIH's own Euler motor
#: model in the docstring of the SIH vehicle mapping.
_HOME = {"quadgen/model/motor.py", "quadgen/px4/vehicle.py"}


def test_the_motor_law_has_one_home():
    assert all(_FORMULA.search(line) for line in _OLD)
    found = []
    for top in ("quadgen", "templates", "px4_app"):
        for path in sorted((ROOT / top).rglob("*")):
            if path.suffix not in (".py", ".j2", ".c", ".h", ".cpp", ".hpp") or "__pycache__" in path.parts:
                continue
            rel = path.relative_to(ROOT).as_posix()
            for i, line in enumerate(path.read_text().splitlines(), 1):
                if _FORMULA.search(line) and rel not in _HOME:
                    found.append(f"{rel}:{i}: {line.strip()}")
    assert not found, "motor-lag formulas outside quadgen/model/motor.py:\n" + "\n".join(found)
    law = (ROOT / "quadgen/model/motor.py").read_text()
    assert _FORMULA.search(law)  # the pattern does recognise the law
