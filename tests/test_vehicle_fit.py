"""`quadgen vehicle fit` (quadgen/vehicle/): a vehicle file and the PX4 parameters from a real PX4 SITL
log of an SIH vehicle whose truth the log records; the stages resume; bad input is one line."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from quadgen.logs.reader import open_log
from quadgen.model.params import load_params
from quadgen.model.vehicle_file import load_vehicle_file
from quadgen.vehicle.fit import VehicleFitError, check_identified
from quadgen.vehicle.vehicle_cli import vehicle_main

LOG = Path(__file__).resolve().parent / "data" / "sih_second_tau80.ulg.gz"


def test_fit_writes_the_vehicle_and_its_params(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """From the log and the weighed mass (arm and yaw ratio measured): Tmax, inertias and the motor lag of
    SIH's truth within the identification targets, a vehicle file that reads back, the module's
    parameters told that vehicle, stock's allocator for it; a second call keeps every stage."""
    p = open_log(LOG).params()
    out = tmp_path / "veh"
    args = ["fit", str(LOG), "--mass", str(p["SIH_MASS"]), "--arm", str(p["SIH_L_ROLL"] / math.sqrt(0.5)),
            "--cd-cl", str(p["SIH_Q_MAX"] / p["SIH_T_MAX"]), "--name", "second", "--out", str(out)]
    assert vehicle_main(args) == 0
    v = load_vehicle_file(out / "vehicle.toml").vehicle
    assert v.m == p["SIH_MASS"] and v.Tmax == pytest.approx(p["SIH_T_MAX"], rel=0.05)
    assert load_params(out / "params.toml").vehicle == v          # --params of any command
    assert v.Ixx == pytest.approx(p["SIH_IXX"], rel=0.25) and v.Izz == pytest.approx(p["SIH_IZZ"], rel=0.25)
    assert v.motor_tau_s == pytest.approx(p["SIH_T_TAU"], rel=0.25)
    unc = json.loads((out / "vehicle_uncertainty.json").read_text())
    assert unc["Tmax"][0] == pytest.approx(v.Tmax) and unc["Tmax"][1] > 0
    rows = {ln.split("\t")[2]: float(ln.split("\t")[3]) for ln in (out / "quadgen.params").read_text().splitlines()
            if not ln.startswith("#")}
    assert rows["QG_MASS"] == pytest.approx(p["SIH_MASS"]) and rows["QG_TMAX"] == pytest.approx(v.Tmax, rel=1e-6)
    stock = (out / "stock_allocation.params").read_text()
    assert "MPC_THR_HOVER" in stock and "CA_ROTOR3_PY" in stock
    state = json.loads((out / "pipeline.json").read_text())
    assert list(state["stages"]) == ["identify", "margins", "px4_params"]
    assert all(s["wall_s"] >= 0 for s in state["stages"].values())
    capsys.readouterr()
    assert vehicle_main(args) == 0
    assert capsys.readouterr().out.count("done before") == 3
    (out / "quadgen.params").unlink()                      # a lost output: that stage (and later) again
    assert vehicle_main(args) == 0
    assert (out / "quadgen.params").is_file()


def test_an_unidentified_quantity_is_refused() -> None:
    with pytest.raises(VehicleFitError, match="does not identify Ixx"):
        check_identified({"Tmax": [8.0, 0.1], "Ixx": [0.01, 0.02], "Iyy": [0.01, 0.001], "Izz": [0.02, 0.001],
                          "motor_tau_s": [0.05, 0.004]})
    check_identified({"Tmax": [8.0, 0.1], "Ixx": [0.01, 0.001], "Iyy": [0.01, 0.001], "Izz": [0.02, 0.001],
                      "motor_tau_s": [0.004, 0.004]})        # a fast motor: its small sigma is enough


@pytest.mark.parametrize("args, msg", [
    (["--mass", "0"], "--mass 0.0"), (["--mass", "nan"], "--mass nan"), (["--mass", "1", "--arm", "-1"], "--arm"),
    (["--mass", "1", "LOGMISSING"], "no such log"),
    (["--mass", "1", "--board", "px4_fmu-v3_default"], "--board needs --px4"),
    (["--mass", "1", "--px4", "TMP/no_tree"], "is not a px4-tree OUT folder")])
def test_bad_input_is_one_line(tmp_path: Path, args: list[str], msg: str) -> None:
    log = str(tmp_path / "none.ulg") if "LOGMISSING" in args else str(LOG)
    args = [a.replace("TMP/", f"{tmp_path}/") for a in args if a != "LOGMISSING"]
    proc = subprocess.run([sys.executable, "-m", "quadgen.cli", "vehicle", "fit", log, *args, "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and msg in lines[0] and "Traceback" not in proc.stderr


def _fitted(tmp_path: Path) -> Path:
    """A vehicle folder fitted to LOG with its mass (the first three stages done)."""
    out = tmp_path / "veh"
    assert vehicle_main(["fit", str(LOG), "--mass", str(open_log(LOG).params()["SIH_MASS"]), "--out", str(out)]) == 0
    return out


def test_agent_stages_train_around_the_identified_lag_and_export(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """--agent: the deployed controller told the fitted vehicle is what the agent trains on, its motor lag
    drawn over the identified value +- 2 sigma (the rest of the robust recipe as shipped), 112 episodes,
    then the export of best.pt for that controller; a failing command is one VehicleFitError."""
    import tomllib

    from quadgen.model.params import DEPLOYED, load_controller
    from quadgen.rl.config import shipped_configs
    from quadgen.vehicle import stages

    out = _fitted(tmp_path)
    calls: list[list[str]] = []

    def fake(args: list[str], what: str) -> None:
        calls.append(args)
        if args[0] == "train":
            (out / "agent").mkdir()
            (out / "agent" / "best.pt").write_text("x")
        else:
            (out / "export").mkdir()
            for f in stages.EXPORTED_C:
                (out / "export" / f).write_text("x")
    monkeypatch.setattr(stages, "_quadgen", fake)
    base = load_params()
    for stage in (stages.agent_stage(base), stages.export_stage()):
        assert all((out / f).is_file() for f in stage.run(out))
    told = load_params(out / stages.CONTROLLER_FILE)
    vehicle = load_vehicle_file(out / "vehicle.toml").vehicle
    assert told.vehicle == vehicle and told.gains == load_controller(DEPLOYED, vehicle).gains
    tau, sigma = json.loads((out / "vehicle_uncertainty.json").read_text())["motor_tau_s"]
    cfg = tomllib.loads((out / stages.TRAIN_CONFIG).read_text())
    shipped = tomllib.loads(shipped_configs()["robust"].read_text())
    assert cfg["randomize"]["motor_tau_s"] == pytest.approx([tau - 2 * sigma, tau + 2 * sigma], abs=1e-4)
    assert {k: v for k, v in cfg["randomize"].items() if k != "motor_tau_s"} == \
        {k: v for k, v in shipped["randomize"].items() if k != "motor_tau_s"}
    train, export = calls
    assert train[:2] == ["train", "--config"] and train[train.index("--episodes") + 1] == "112"
    assert train[train.index("--params") + 1] == str(out / stages.CONTROLLER_FILE)
    assert train[train.index("--reward") + 1] == "paired_position_squared_error"
    assert export[:2] == ["export", str(out / "agent" / "best.pt")]
    assert stages._exported(out) == out / "export"
    monkeypatch.undo()
    with pytest.raises(VehicleFitError, match="exporting the agent failed"):
        stages._quadgen(["export", str(tmp_path / "none.pt"), "--out", str(tmp_path / "e")], "exporting the agent")


def test_static_stage_searches_every_gain_at_the_identified_lag(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """--static: optimize-gains --all-gains on the deployed controller told the vehicle, in SIH's estimator
    noise, at the identified motor lag and its +2 sigma; the QG_* parameters of what it found."""
    from quadgen.model.params import DEPLOYED, load_controller
    from quadgen.sim.conditions.params_record import params_toml
    from quadgen.vehicle import stages

    out = _fitted(tmp_path)
    calls: list[list[str]] = []

    def fake(args: list[str], what: str) -> None:
        calls.append(args)
        told = load_params(args[args.index("--params") + 1])
        found = told.__class__(**{**told.__dict__, "gains": told.gains.__class__(
            **{**told.gains.__dict__, "kP1_xy": 2.0 * told.gains.kP1_xy})})
        Path(args[args.index("--out") + 1]).write_text(params_toml(found))
    monkeypatch.setattr(stages, "_quadgen", fake)
    outputs = stages.static_stage(load_params()).run(out)
    assert all((out / f).is_file() for f in outputs)
    (args,) = calls
    tau, sigma = json.loads((out / "vehicle_uncertainty.json").read_text())["motor_tau_s"]
    lags = [float(v) for v in args[args.index("--lags") + 1].split(",")]
    assert args[:2] == ["optimize-gains", "--all-gains"] and args[args.index("--scenario") + 1] == "sih_estimator"
    assert lags == pytest.approx([tau, tau + 2 * sigma], abs=1e-4)
    vehicle = load_vehicle_file(out / "vehicle.toml").vehicle
    kp = 2.0 * load_controller(DEPLOYED, vehicle).gains.kP1_xy
    rows = {ln.split("\t")[2]: float(ln.split("\t")[3])
            for ln in (out / stages.STATIC_PARAMS).read_text().splitlines() if not ln.startswith("#")}
    assert rows["QG_KP1_XY"] == pytest.approx(kp, rel=1e-6) and rows["QG_MASS"] == pytest.approx(vehicle.m)


def test_with_static_the_agent_trains_and_exports_around_the_static_optimum(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """--static --agent: the agent's neutral action is the static optimum (its gains the warm start and its
    file the training's and the export's --params), and a board image carries its QG_* parameters."""
    from quadgen.sim.conditions.gains_file import load_gains
    from quadgen.sim.conditions.params_record import params_toml
    from quadgen.vehicle import stages

    out = _fitted(tmp_path)
    calls: list[list[str]] = []
    told = stages.write_told(out, load_params())
    found = told.__class__(**{**told.__dict__, "gains": told.gains.__class__(
        **{**told.gains.__dict__, "kP1_att": 1.5 * told.gains.kP1_att})})
    (out / stages.STATIC_FILE).write_text(params_toml(found))

    def fake(args: list[str], what: str) -> None:
        calls.append(args)
        (out / "agent").mkdir(exist_ok=True)
        (out / "agent" / "best.pt").write_text("x")
    monkeypatch.setattr(stages, "_quadgen", fake)
    stages.agent_stage(load_params(), on_static=True).run(out)
    stages.export_stage(on_static=True).run(out)
    train, export = calls
    for args in (train, export):
        assert args[args.index("--params") + 1] == str(out / stages.STATIC_FILE)
    warm = load_gains(out / stages.WARM_START_FILE, told)
    assert warm == pytest.approx(found.gains.to_vector())
    assert warm != pytest.approx(told.gains.to_vector())
    assert stages.base_controller(True) == (stages.STATIC_FILE, stages.STATIC_PARAMS)
    assert stages.base_controller(False) == (stages.CONTROLLER_FILE, "quadgen.params")


def test_fit_static_agent_chains_the_static_optimum_into_the_agent(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """``vehicle fit --static --agent``: the search runs first, then the agent trains and is exported on its
    file; the closing line names the static optimum's .params; a second call keeps every stage."""
    from quadgen.sim.conditions.params_record import params_toml
    from quadgen.vehicle import stages

    out = _fitted(tmp_path)
    calls: list[list[str]] = []

    def fake(args: list[str], what: str) -> None:
        calls.append(args)
        if args[0] == "optimize-gains":
            Path(args[args.index("--out") + 1]).write_text(params_toml(load_params(args[args.index("--params") + 1])))
        elif args[0] == "train":
            (out / "agent").mkdir(exist_ok=True)
            (out / "agent" / "best.pt").write_text("x")
        else:
            (out / "export").mkdir(exist_ok=True)
            for f in stages.EXPORTED_C:
                (out / "export" / f).write_text("x")
    monkeypatch.setattr(stages, "_quadgen", fake)
    args = ["fit", str(LOG), "--mass", str(open_log(LOG).params()["SIH_MASS"]), "--out", str(out), "--static",
            "--agent"]
    capsys.readouterr()
    assert vehicle_main(args) in (0, 1)
    last = capsys.readouterr().out.splitlines()[-1]
    assert "ready" in last and stages.STATIC_PARAMS in last
    deploy = json.loads((out / "pipeline.json").read_text())["deploy"]       # what the folder deploys
    assert deploy == {"params": stages.STATIC_FILE, "qgc_params": stages.STATIC_PARAMS, "generated": "export"}
    assert [c[0] for c in calls] == ["optimize-gains", "train", "export"]
    assert all(c[c.index("--params") + 1] == str(out / stages.STATIC_FILE) for c in calls[1:])
    assert vehicle_main(args) in (0, 1) and len(calls) == 3
