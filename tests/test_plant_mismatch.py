"""Plant mismatch: the simulated vehicle differs from the controller's model.

The two-call step (controller_step on the model's P, plant_step on the plant's) equals the fused
closed_loop_step when the two are the same vehicle; a heavier plant sags by the hover-thrust error the
paper's controller (no integrator) leaves; per-vehicle P works on every backend; plant files are
validated like parameter files; every command takes --plant-params."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadgen.cli import main
from quadgen.model import layout
from quadgen.model.params import ParamsError
from quadgen.sim.conditions.plant_params import PlantSpec, load_plant_params, plant_toml, scaled_plant
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.engine.flight import PlantMismatch
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.reference.trajectories import CircuitTrajectory

SHORT = CircuitTrajectory(takeoff_s=1.0, hover1_s=0.5, circle_s=2.0, hover2_s=0.5, landing_s=1.0,
                          altitude_m=1.0, radius_m=1.0)


@pytest.mark.parametrize("scenario", ["nominal", "outdoor"])
def test_two_call_step_equals_fused_step(params, scenario):
    seeds = [0, 1, 2]
    fused = fly(make_flight(params, scenario, "paper", 3, "c"), seeds)
    be = load_backend("c", params)
    flight = make_flight(params, scenario, "paper", 3, PlantMismatch(be, load_backend("c", params)))
    assert flight.mismatch
    two = fly(flight, seeds)
    np.testing.assert_allclose(two.x, fused.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(two.err_norm, fused.err_norm, rtol=0, atol=1e-12)


def test_same_plant_keeps_the_fused_step(params):
    flight = make_flight(params, "nominal", SHORT, 2, "c", plant=scaled_plant(params, 1.0, 1.0))
    assert not flight.mismatch and flight.plant_P is None
    flight.set_plant(np.tile(params.to_vector(), (2, 1)))
    assert not flight.mismatch


def test_heavier_plant_sags_by_the_hover_thrust_error(params):
    """+20 % mass, unknown to the feedback linearisation: the altitude loop (PD, no integrator) holds
    the hover with e_z = g (m_plant / m_model - 1) / (k_P1,z k_P2,z) (eq 9) below the reference."""
    nominal = fly(make_flight(params, "nominal", "paper", 1, "c"), [0])
    heavy = fly(make_flight(params, "nominal", "paper", 1, "c", plant=scaled_plant(params, 1.2)), [0])
    hover = (nominal.t > 11.5) & (nominal.t < 12.5)   # the first hover, settled
    sag = float(np.mean(heavy.x[hover, 0, 2] - heavy.ref[hover, 0, 2]))   # NED: positive z is below
    g, gains = params.vehicle.g, params.gains
    expected = g * 0.2 / (gains.kP1_z * gains.kP2_z)
    assert sag == pytest.approx(expected, rel=0.03)
    assert abs(float(np.mean(nominal.x[hover, 0, 2] - nominal.ref[hover, 0, 2]))) < 1e-6
    assert not np.allclose(heavy.err_norm, nominal.err_norm)


def test_params_file_is_not_a_mismatch(params, tmp_path):
    """--params changes model and plant together: the same mass +20 % then leaves no sag."""
    path = tmp_path / "heavy_model.toml"
    path.write_text(f"[vehicle]\nm = {params.vehicle.m * 1.2!r}\n")
    from quadgen.model.params import load_params

    model = load_params(path)
    log = fly(make_flight(model, "nominal", "paper", 1, "c"), [0])
    hover = (log.t > 11.5) & (log.t < 12.5)
    assert abs(float(np.mean(log.x[hover, 0, 2] - log.ref[hover, 0, 2]))) < 1e-6


@pytest.mark.parametrize("backend", ["c", "numpy", "casadi"])
def test_per_vehicle_plant(params, backend):
    """One P per vehicle: the vehicles with the model's P fly the model's flight, the heavy one differs."""
    fused = fly(make_flight(params, "nominal", SHORT, 3, backend), [0, 1, 2])
    flight = make_flight(params, "nominal", SHORT, 3, backend)
    P = np.tile(params.to_vector(), (3, 1))
    P[1, layout.PARAMS.index("m")] *= 1.2
    P[1, layout.PARAMS.index("Ixx")] *= 1.3
    flight.set_plant(P)
    assert flight.mismatch
    log = fly(flight, [0, 1, 2])
    np.testing.assert_allclose(log.x[:, [0, 2]], fused.x[:, [0, 2]], rtol=0, atol=1e-12)
    assert np.max(np.abs(log.x[:, 1] - fused.x[:, 1])) > 1e-4
    single = fly(make_flight(params, "nominal", SHORT, 1, backend, plant=PlantSpec(_with(params, m=1.2, Ixx=1.3))),
                 [1])
    np.testing.assert_allclose(log.x[:, 1], single.x[:, 0], rtol=0, atol=1e-12)


def _with(params, **factors):
    from quadgen.sim.conditions.plant_params import plant_from_dict

    v = params.vehicle
    return plant_from_dict({"vehicle": {k: getattr(v, k) * f for k, f in factors.items()}}, params).params


def test_plant_table_sets_drag_and_motor_lag(params, tmp_path):
    path = tmp_path / "plant.toml"
    path.write_text("[vehicle]\nTmax = 9.0\n[plant]\ndrag_xy = 0.2\ndrag_z = 0.07\nmotor_tau_s = 0.04\n")
    plant = load_plant_params(path, params)
    assert plant.params.vehicle.Tmax == 9.0 and plant.params.vehicle.m == params.vehicle.m
    assert plant.params.gains == params.gains and plant.params.controller == params.controller
    from quadgen.sim.conditions.scenarios import get_scenario

    scen = plant.scenario(get_scenario("nominal"))
    assert scen.drag and scen.drag_xy == 0.2 and scen.drag_z == 0.07 and scen.motor_tau_s == 0.04
    assert plant.differs_from(params)
    back = tmp_path / "back.toml"
    back.write_text(plant_toml(plant))
    again = load_plant_params(back, params)
    assert again.params == plant.params and (again.drag_xy, again.drag_z, again.motor_tau_s) == (0.2, 0.07, 0.04)


BAD = [
    ("[vehicle]\nmass = 1.4\n", ["unknown key 'vehicle.mass'", "valid keys here:", "Ixx"]),
    ('[vehicle]\nm = "heavy"\n', ["'vehicle.m' must be a number"]),
    ("[vehicle]\nm = -1.0\n", ["'vehicle.m' must be positive"]),
    ("[vehicle]\nIzz = 0.1\n", ["triangle inequality"]),
    ("[vehicle]\nTmax = 2.0\n", ["'vehicle.Tmax'", "must exceed the weight"]),
    ("[gains]\nkP1_att = 5.0\n", ["'gains' in a plant-parameter file", "--params"]),
    ("[plant]\ntau = 0.1\n", ["unknown key 'plant.tau'", "drag_xy, drag_z, motor_tau_s"]),
    ("[plant]\nmotor_tau_s = -0.1\n", ["'plant.motor_tau_s' must not be negative"]),
    ("[vehicle\n", ["not valid TOML"]),
]


@pytest.mark.parametrize(("text", "parts"), BAD)
def test_bad_plant_files(params, tmp_path, text, parts):
    path = tmp_path / "plant.toml"
    path.write_text(text)
    with pytest.raises(ParamsError) as info:
        load_plant_params(path, params)
    message = str(info.value)
    assert "\n" not in message and str(path) in message, message
    for part in parts:
        assert part in message, message
    with pytest.raises(ParamsError, match="plant-parameter file not found"):
        load_plant_params(tmp_path / "none.toml", params)


@pytest.mark.parametrize("command", [["simulate"], ["evaluate"], ["sitl", "--manual"], ["optimize-gains"],
                                     ["train", "--episodes", "1"]])
def test_cli_bad_plant_file(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "plant.toml"
    path.write_text("[vehicle]\nm = 0.0\n")
    rc = main([*command, "--plant-params", str(path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and str(path) in err and "vehicle.m" in err, err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out").exists()


def test_cli_simulate_sitl_evaluate_fly_the_plant(tmp_path, capsys):
    """simulate, sitl (the generated float C controller against the plant backend) and evaluate fly the
    same heavier vehicle (a 6 s trajectory); the paper's lines are not printed beside a mismatched flight."""
    path = tmp_path / "heavy.toml"
    path.write_text("[vehicle]\nm = 1.44\n")
    traj = tmp_path / "hop.csv"
    traj.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n4,1,0.5,-1,0.3\n6,1,0.5,-1,0.3\n")
    fly_args = ["--json", "--trajectory", str(traj)]
    assert main(["simulate", *fly_args]) == 0
    nominal = json.loads(capsys.readouterr().out)
    assert main(["simulate", *fly_args, "--plant-params", str(path), "--out", str(tmp_path / "sim")]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert main(["sitl", "--manual", *fly_args, "--plant-params", str(path)]) == 0
    sitl = json.loads(capsys.readouterr().out)
    assert sim["plant_params"] == str(path) and not sim["paper_task"]
    assert sim["rmse"] != nominal["rmse"]
    assert sitl["rmse"] == pytest.approx(sim["rmse"], rel=1e-4)
    assert (tmp_path / "sim" / "plant_params_used.toml").is_file()
    assert main(["evaluate", *fly_args, "--plant-params", str(path), "--static", "none"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["manual_rmse"] == pytest.approx(sim["rmse"], rel=1e-12) and ev["plant_params"] == str(path)


def test_train_records_the_plant(tmp_path, capsys, monkeypatch):
    """A (one-second) training run flies the plant and keeps its file for --resume; a different plant
    on resume is refused."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "heavy.toml"
    path.write_text("[vehicle]\nm = 1.44\n")
    out = tmp_path / "run"
    assert main(["train", "--max-wall-s", "1", "--no-progress", "--plant-params", str(path), "--out", str(out)]) == 0
    capsys.readouterr()
    assert "m = 1.44" in (out / "plant_params.toml").read_text()
    assert json.loads((out / "run.json").read_text())["plant_params"] == str(path)
    other = tmp_path / "light.toml"
    other.write_text("[vehicle]\nm = 1.0\n")
    rc = main(["train", "--resume", "--out", str(out), "--max-wall-s", "2", "--plant-params", str(other)])
    assert rc == 2 and "differs from the simulated vehicle of the run" in capsys.readouterr().err
