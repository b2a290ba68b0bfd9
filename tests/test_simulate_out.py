"""`quadgen simulate --out DIR` into the folder of an earlier run: the earlier run's files this one does not
rewrite are removed, and ``DIR/run.json`` (written last) records what made the folder."""

from __future__ import annotations

import json

import pytest

from quadgen.cli import main


@pytest.fixture(scope="module")
def hop(tmp_path_factory):
    path = tmp_path_factory.mktemp("traj") / "hop.csv"
    path.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n4,1.5,0.5,-1.2,0.4\n6,1.5,0.5,-1.2,0.4\n")
    return str(path)


def test_a_second_run_leaves_no_file_of_the_first(capsys, tmp_path, hop):
    """Was: the old timeseries_controller.csv stayed beside the new files, and nothing recorded the run."""
    out = tmp_path / "sim"
    plant = tmp_path / "plant.toml"
    plant.write_text("[vehicle]\nm = 1.32\n")
    assert main(["simulate", "--trajectory", hop, "--out", str(out), "--controller-log", "--plant-params", str(plant),
                 "--seed", "3"]) == 0
    mine = out / "notes.txt"
    mine.write_text("the user's own file\n")
    first = json.loads((out / "run.json").read_text())
    assert {"timeseries_controller.csv", "plant_params_used.toml"} <= set(first["files"])
    capsys.readouterr()
    argv = ["simulate", "--trajectory", hop, "--out", str(out), "--scenario", "sensor_noise", "--seed", "7"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert not (out / "timeseries_controller.csv").exists() and not (out / "plant_params_used.toml").exists()
    assert "removed" in err and "timeseries_controller.csv" in err
    assert mine.read_text() == "the user's own file\n"  # files of other names are never touched
    run = json.loads((out / "run.json").read_text())
    assert sorted([*run["files"], "run.json"]) == sorted(p.name for p in out.iterdir() if p.name != "notes.txt")
    assert run["command"] == "quadgen simulate " + " ".join(argv[1:])
    assert run["scenario"] == "sensor_noise" and run["scenario_flown"]["sensor_noise"] is True
    assert run["seed"] == 7 and run["controller"] == "paper" and run["gains"] == "manual"
    assert run["plant_params"] is None and run["diverged"] is None and run["rmse"] > 0
    assert run["quadgen_version"] and run["quadgen_version"] != "unknown"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_run_json_names_a_named_controller(capsys, tmp_path, hop):
    from importlib import resources

    cascade = resources.files("quadgen") / "data" / "controllers" / "cascade.toml"
    out = tmp_path / "sim"
    assert main(["simulate", "--trajectory", hop, "--out", str(out), "--params", str(cascade)]) == 0
    assert json.loads((out / "run.json").read_text())["controller"] == "cascade"
