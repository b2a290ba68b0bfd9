"""Scenario files: the shipped named scenarios are the old built-in definitions (flights bit for bit),
files round-trip, every bad file is one clear error naming the file and the key, and every command
that takes --scenario takes a file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadgen.cli import main
from quadgen.sim.conditions.disturbances import Gust
from quadgen.sim.conditions.scenario_config import ScenarioConfig, ScenarioError
from quadgen.sim.conditions.scenario_files import (
    read_scenario_file,
    scenario_from_table,
    scenario_toml,
    shipped_scenarios,
)
from quadgen.sim.conditions.scenarios import get_scenario, scenario_names
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight

# The named scenarios as they were defined in code before they became shipped files.
_GUSTS = (Gust(amplitude_mps=2.5, start_s=17.5, duration_s=2.0, direction_ned=(0.0, 1.0, 0.0)),
          Gust(amplitude_mps=2.0, start_s=27.5, duration_s=1.5, direction_ned=(1.0, 0.0, 0.0)))
OLD = {
    "nominal": ScenarioConfig(name="nominal"),
    "drag_gyro": ScenarioConfig(name="drag_gyro", drag=True, gyro=True),
    "wind": ScenarioConfig(name="wind", drag=True, mean_wind=True, turbulence=True, gust=True, gusts=_GUSTS),
    "sensor_noise": ScenarioConfig(name="sensor_noise", sensor_noise=True),
    "gps_bias": ScenarioConfig(name="gps_bias", gps=True),
    "motor_lag": ScenarioConfig(name="motor_lag", motor_tau_s=0.025),
    "outdoor": ScenarioConfig(name="outdoor", drag=True, gyro=True, mean_wind=True, turbulence=True, gust=True,
                              sensor_noise=True, gps=True, motor_tau_s=0.025),
}


def test_shipped_names_and_order():
    names = scenario_names()
    assert names[:7] == tuple(OLD)
    assert {"wind3", "wind5", "motor_lag25", "motor_lag50", "gps_walk"} <= set(names)
    assert all(shipped_scenarios()[n].name == n and shipped_scenarios()[n].description for n in names)


@pytest.mark.parametrize("name", list(OLD))
def test_named_scenarios_are_the_old_definitions(name):
    assert get_scenario(name) == OLD[name]


def test_new_scenarios_say_what_they_are():
    wind3, wind5 = get_scenario("wind3"), get_scenario("wind5")
    assert wind3 == OLD["wind"].replace(name="wind3")
    assert wind5 == OLD["wind"].replace(name="wind5", mean_wind_ned=(0.0, 5.0, 0.0))
    assert get_scenario("motor_lag25") == OLD["motor_lag"].replace(name="motor_lag25")
    assert get_scenario("motor_lag50") == OLD["motor_lag"].replace(name="motor_lag50", motor_tau_s=0.05)
    walk = get_scenario("gps_walk")
    assert walk.gps and walk.gps_bias_std == (0.0, 0.0, 0.0) and walk.gps_walk == OLD["gps_bias"].gps_walk


@pytest.mark.parametrize("name", list(OLD))
def test_named_flights_bit_identical(name, params):
    """A 45 s flight of two seeds under the shipped file equals the one under the old definition."""
    seeds = [3, 11]
    logs = [fly(make_flight(params, scen, "paper", 2, "c"), seeds) for scen in (name, OLD[name])]
    assert np.array_equal(logs[0].x, logs[1].x) and np.array_equal(logs[0].err_norm, logs[1].err_norm)


@pytest.mark.parametrize("name", scenario_names())
def test_round_trip(name, tmp_path):
    cfg = get_scenario(name)
    path = tmp_path / "copy.toml"
    path.write_text(scenario_toml(cfg))
    back = read_scenario_file(path)
    assert back == cfg and back.description == cfg.description


def test_file_by_path_partial_keys_and_wind_speed(tmp_path):
    path = tmp_path / "breeze.toml"
    path.write_text('drag = true\nmean_wind = true\nmean_wind_speed_mps = 4.0\nmean_wind_towards_deg = 180\n')
    cfg = get_scenario(str(path))
    assert cfg.name == "breeze" and cfg.mean_wind_ned == (-4.0, 0.0, 0.0) and not cfg.turbulence
    assert cfg.drag_xy == ScenarioConfig().drag_xy          # keys not given keep the defaults
    oblique = scenario_from_table({"drag": True, "mean_wind": True, "mean_wind_speed_mps": 2.0,
                                   "mean_wind_towards_deg": 45.0})
    assert oblique.mean_wind_ned == pytest.approx((2 ** 0.5, 2 ** 0.5, 0.0))


BAD = [
    ("dreg = true\n", ["unknown key 'dreg'", "valid keys:", "drag_xy", "mean_wind_ned"]),
    ('drag = "yes"\n', ["'drag' must be true or false"]),
    ('w20 = "strong"\n', ["'w20' must be a finite number"]),
    ("drag = true\ndrag_xy = -0.1\n", ["'drag_xy' must not be negative"]),
    ("gps = true\ngps_walk = [0.1, -0.1, 0.0]\n", ["'gps_walk' must not be negative"]),
    ("pos_noise = [0.1, 0.1]\n", ["'pos_noise' must be three finite numbers"]),
    ("mean_wind = true\n", ["wind is on but rotor drag is off"]),
    ("name = 3\n", ["'name' must be a string"]),
    ("drag = true\ngust = true\n[[gusts]]\namplitude_mps = 1.0\nstart_s = 1.0\nduration_s = 1.0\nspeed = 2\n",
     ["unknown key 'gusts[0].speed'", "amplitude_mps, start_s, duration_s, direction_ned"]),
    ("drag = true\ngust = true\n[[gusts]]\namplitude_mps = 1.0\nduration_s = 1.0\n", ["'gusts[0]' has no 'start_s'"]),
    ("drag = true\ngust = true\n[[gusts]]\namplitude_mps = -1.0\nstart_s = 1.0\nduration_s = 1.0\n",
     ["'gusts[0]'", "must not be negative"]),
    ("mean_wind_speed_mps = 3.0\n", ["needs 'mean_wind_towards_deg'"]),
    ("mean_wind_speed_mps = 3.0\nmean_wind_towards_deg = 0.0\nmean_wind_ned = [1.0, 0.0, 0.0]\n", ["give one of them"]),
    ("drag = true\nmean_wind = true\nmean_wind_speed_mps = -3.0\nmean_wind_towards_deg = 0.0\n",
     ["'mean_wind_speed_mps' must not be negative"]),
    ("drag = [true\n", ["not valid TOML"]),
]


@pytest.mark.parametrize(("text", "parts"), BAD)
def test_bad_files_are_one_clear_error(text, parts, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        get_scenario(str(path))
    message = str(info.value)
    assert "\n" not in message and str(path) in message, message
    for part in parts:
        assert part in message, message


def test_missing_folder_and_unknown_name(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        get_scenario(str(tmp_path / "nothing.toml"))
    with pytest.raises(ScenarioError, match="is a folder"):
        get_scenario(str(tmp_path) + "/")
    with pytest.raises(ScenarioError, match="or a scenario file"):
        get_scenario("storm")


def test_cli_takes_a_scenario_file(tmp_path, capsys):
    path = tmp_path / "lag.toml"
    path.write_text(scenario_toml(get_scenario("motor_lag")))
    for spec in ("motor_lag", str(path)):
        assert main(["simulate", "--scenario", spec, "--json"]) == 0
    by_name, by_file = (json.loads(line) for line in capsys.readouterr().out.strip().splitlines())
    assert by_name["rmse"] == by_file["rmse"] and by_name["bin_counts"] == by_file["bin_counts"]


@pytest.mark.parametrize("command", [["simulate"], ["evaluate"], ["train", "--episodes", "1"], ["sitl"],
                                     ["optimize-gains"], ["export"], ["run"]])
def test_cli_bad_scenario_file(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "bad.toml"
    path.write_text("drag = true\nturbulence = true\nw20 = -5.0\n")
    rc = main([*command, "--scenario", str(path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and str(path) in err and "'w20'" in err, err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out").exists()



def test_base_scenario(tmp_path):
    """``base = NAME``: the named scenario with the file's keys changed (the sweep files' form)."""
    path = tmp_path / "gusty.toml"
    path.write_text('base = "outdoor"\nw20 = 8.0\nmotor_tau_s = 0.04\n')
    cfg = get_scenario(str(path))
    assert cfg == OLD["outdoor"].replace(name="gusty", w20=8.0, motor_tau_s=0.04)
    assert "outdoor" in cfg.description
    path.write_text('base = "storm"\n')
    with pytest.raises(ScenarioError, match="'base' must name a shipped scenario"):
        get_scenario(str(path))


def test_the_former_motor_keys_are_read(tmp_path):
    """Scenario files and checkpoints written before the motor lag became ``motor_tau_s`` hold the
    switch ``motor_lag`` and the time constant ``motor_tau``: they read as the same scenario."""
    old = {"motor_lag": True, "motor_tau": 0.05}
    assert scenario_from_table(old) == ScenarioConfig(motor_tau_s=0.05) == ScenarioConfig(**old)
    assert scenario_from_table({"motor_lag": False, "motor_tau": 0.025}).motor_tau_s == 0.0
    assert ScenarioConfig(motor_lag=True).motor_tau_s == 0.025
    assert get_scenario("motor_lag").replace(motor_tau=0.05) == get_scenario("motor_lag50").replace(name="motor_lag")
    assert get_scenario("nominal").replace(motor_tau=0.05).motor_tau_s is None   # a lag that is off stays off
    with pytest.raises(ScenarioError, match="give 'motor_tau_s' only"):
        scenario_from_table({"motor_lag": True, "motor_tau_s": 0.05})
    with pytest.raises(ScenarioError, match="'motor_tau_s' must be a finite number >= 0"):
        scenario_from_table({"motor_tau_s": -0.01})
    # No key: the vehicle's; the file written for it leaves the key out and reads back the same.
    path = tmp_path / "plain.toml"
    path.write_text(scenario_toml(get_scenario("wind")))
    assert "\nmotor_tau_s" not in path.read_text() and get_scenario(str(path)) == get_scenario("wind")
