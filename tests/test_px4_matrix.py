"""The named missions and the comparison matrix of `quadgen px4` (quadgen/px4/missions.py, matrix.py,
matrix_run.py, record.py), without PX4: each mission's phases and checks, the shipped matrix and the
errors of a bad one, the record's ratios and acceptance, and the unattended loop (resume, the re-flight
of a run the simulation lost at take-off) with the flight itself replaced."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from quadgen.model.params import load_params
from quadgen.px4 import matrix_run
from quadgen.px4 import run as px4run
from quadgen.px4.cells import CONTROLLER_CHOICES
from quadgen.px4.matrix import DEFAULT_MATRIX, MatrixError, load_matrix
from quadgen.px4.mission import Mission
from quadgen.px4.missions import MISSIONS, PHASES, MissionPlan, MissionPlanError, get_mission
from quadgen.px4.record import SHIPPED, build_record
from quadgen.px4.reference import StepWindow
from quadgen.px4.vehicle import sih_vehicle

NOMINAL = sih_vehicle(load_params(), 0.05)
LINK_LOSS_FS = {"t": 62.2, "nav_state": "AUTO_LOITER", "cause": [px4run.EXPECTED_FAILSAFE_CAUSE], "messages": []}


# -- missions ----------------------------------------------------------------------------------------
def test_every_mission_is_flyable_and_the_executor_has_its_phases() -> None:
    """Each named mission starts with take-off, ends on the ground, has a window iff it has Offboard,
    and every phase but the ending's Land has a step in the executor."""
    params = load_params()
    assert {"takeoff_land", "square", "circle", "figure8", "step_rtl", "link_loss"} <= set(MISSIONS)
    for plan in MISSIONS.values():
        assert plan.phases[0] == "takeoff" and plan.phases[-1] in ("land", "rtl")
        assert (plan.offboard_window(params) is None) == (not plan.has_offboard)
        for phase in plan.phases:
            assert hasattr(Mission, f"_{phase}"), phase
    step = MISSIONS["step_rtl"]
    win = step.offboard_window(params)
    assert isinstance(win, StepWindow) and win.corners == ((8.0, 0.0, 0.0),) and step.takeoff_alt(params) == 10.0
    assert step.px4_params["RTL_RETURN_ALT"] == 10.0          # home at the height it flies, no climb to 60 m
    assert MISSIONS["circle"].takeoff_alt(params) == params.trajectory.altitude_m


@pytest.mark.parametrize("phases, msg", [
    (("takeoff", "hold"), "end with"), (("hold", "land"), "start with"), (("takeoff", "land", "hold"), "order"),
    (("takeoff", "offboard", "land"), "window"), (("takeoff", "land", "rtl"), "end with"),
    (("takeoff", "fly", "land"), "order")])
def test_a_bad_mission_plan_is_refused(phases: tuple[str, ...], msg: str) -> None:
    with pytest.raises(MissionPlanError, match=msg):
        MissionPlan("x", "bad", phases)
    with pytest.raises(MissionPlanError, match="unknown mission"):
        get_mission("loop")
    assert set(PHASES) >= {p for m in MISSIONS.values() for p in m.phases}


def _flown(phases: dict, failsafes: list[dict]) -> dict:
    return {"result": "flown", "takeoff": True, "failsafes": failsafes, "disarmed_in_air": False,
            "lost_control": False, "landed_and_disarmed": True, "mission": {"phases": phases}}


def test_checks_follow_the_mission() -> None:
    """Take-off and land expects no failsafe at all; the link-loss mission exactly its own; step and
    RTL is judged on RTL's landing, not a Land it never flies; a stalled stream fails Offboard ones."""
    tl = _flown({"takeoff": {"ok": True}, "hold": {"ok": True}, "land": {"ok": True}}, [])
    got = px4run.checks(tl, MISSIONS["takeoff_land"])
    assert all(got.values()) and "offboard" not in got and "link_loss_failsafe" not in got
    assert not px4run.checks({**tl, "failsafes": [LINK_LOSS_FS]}, MISSIONS["takeoff_land"])["no_other_failsafe"]
    rtl = _flown({"takeoff": {"ok": True}, "offboard": {"ok": True, "stream_hz": 60.0, "stream_max_gap_s": 0.05},
                  "rtl": {"ok": True}}, [])
    got = px4run.checks(rtl, MISSIONS["step_rtl"])
    assert all(got.values()) and "land" not in got and got["rtl"]
    rtl["mission"]["phases"]["rtl"]["ok"] = False
    assert not px4run.checks(rtl, MISSIONS["step_rtl"])["rtl"]
    loss = _flown({"takeoff": {"ok": True}, "land": {"ok": True},
                   "link_loss": {"ok": True, "t_start": 55.0, "t_loss": 61.2, "t_end": 75.0}}, [LINK_LOSS_FS])
    assert all(px4run.checks(loss, MISSIONS["link_loss"]).values())
    assert not px4run.checks({**loss, "lost_control": True}, MISSIONS["link_loss"])["no_loss_of_control"]


# -- the matrix file ------------------------------------------------------------------------------------
def test_the_shipped_matrix_is_the_comparison() -> None:
    """Every mission on the nominal vehicle with stock, both quadgen controllers and both agents; the square
    and the circle on the ten variants (lag 5/80/120 ms, mass x1.3/x0.7, inertia x0.5/x2, drag, and two
    that change in flight: a payload, battery sag with slower motors)."""
    m = load_matrix(DEFAULT_MATRIX, NOMINAL, CONTROLLER_CHOICES)
    assert m.runs == 3 and m.speed >= 1.0
    nominal = [c for c in m.cells if c.variant.name == "nominal"]
    comparison = {"takeoff_land", "square", "circle", "figure8", "step_rtl", "link_loss"}   # not the ident flight
    assert {c.mission for c in nominal} == comparison and {c.controller for c in nominal} == {
        "stock", "cascade", "agent+cascade", "paper", "agent"}
    variants = {c.variant.name: c.variant for c in m.cells if c.variant.name != "nominal"}
    assert len(variants) == 10 and len(m.cells) == 6 * 5 + 10 * 2 * 3
    assert {c.controller for c in m.cells if c.variant.name != "nominal"} == {"stock", "cascade", "agent+cascade"}
    changing = {n for n, v in variants.items() if v.changes}
    assert changing == {"payload +30% at 12 s", "battery sag, hot ESC"}
    assert sorted(v.lag_s for v in variants.values() if v.lag_s != 0.05) == [0.005, 0.08, 0.12]
    heavy = variants["mass x1.3"].overrides(NOMINAL)
    assert heavy == {"SIH_MASS": pytest.approx(1.3 * NOMINAL["SIH_MASS"])}
    assert variants["inertia x2"].overrides(NOMINAL)["SIH_IZZ"] == pytest.approx(2 * NOMINAL["SIH_IZZ"])
    assert variants["drag"].overrides(NOMINAL) == {"SIH_KDV": 0.2}
    assert len({c.key for c in m.cells}) == len(m.cells)       # one runs-file prefix per cell


@pytest.mark.parametrize("text, msg", [
    ("runs = 0", "runs"), ("bogus = 1", "unknown key"),
    ('[nominal]\nmissions = ["loop"]\ncontrollers = ["stock"]', "unknown 'loop'"),
    ('[nominal]\nmissions = ["square"]\ncontrollers = ["pid"]', "unknown 'pid'"),
    ('[nominal]\nmissions = ["square"]', "exactly"),
    ('[[variant]]\nname = "a"\nscale = { SIH_MASS = -1 }', "positive"),
    ('[[variant]]\nname = "a"\nscale = { SIH_T_TAU = 2 }', "lag_s"),
    ('[[variant]]\nname = "a"\nlag_s = 0.001', ">= 0.002"),
    ('[[variant]]\nname = "a"\nset = { SIH_KDV = -0.1 }', "negative"),
    ('[[variant]]\nname = "a"\nlag_s = 0.05', "nominal vehicle again"),
    ('[[variant]]\nname = "a"\nlag_s = 0.1\n[[variant]]\nname = "a"\nlag_s = 0.2', "distinct"),
    ("runs = [", "not valid TOML")])
def test_a_bad_matrix_is_one_line(tmp_path: Path, text: str, msg: str) -> None:
    nominal = '[nominal]\nmissions = ["square"]\ncontrollers = ["stock"]\n'
    variants = '[variants]\nmissions = ["square"]\ncontrollers = ["stock"]\n'
    if text.startswith("[nominal]"):            # replaces the nominal group
        body = text + "\n" + variants
    elif text.startswith("[["):                 # variants come last
        body = nominal + variants + text
    else:                                       # top-level keys come first
        body = text + "\n" + nominal + variants
    f = tmp_path / "m.toml"
    f.write_text(body)
    with pytest.raises(MatrixError, match=msg):
        load_matrix(f, NOMINAL, CONTROLLER_CHOICES)
    with pytest.raises(MatrixError, match="cannot read"):
        load_matrix(tmp_path / "none.toml", NOMINAL, CONTROLLER_CHOICES)


def test_cli_matrix_bad_input_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "m.toml"
    bad.write_text("runs = -1\n")
    for args, msg in ((["--matrix", str(bad)], "runs = -1"), (["--matrix"], "not a px4-tree OUT folder"),
                      (["--matrix", str(tmp_path / "nope.toml")], "cannot read")):
        p = subprocess.run([sys.executable, "-m", "quadgen.cli", "px4", "--px4", str(tmp_path), *args],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and msg in lines[0] and "Traceback" not in p.stderr


# -- the record -----------------------------------------------------------------------------------------
def _run(gains: str, pos: float, lag: float = 0.05, name: str = "square", lost: bool = False,
         t03: float | None = 2.0, **extra: object) -> dict:
    return {"gains": gains, "motor_lag_s": lag, "mission_name": name, "lost_control": lost,
            "landed_and_disarmed": not lost, "passed": not lost, "att_err_rmse_rad": 0.05, "max_tilt_deg": 30.0,
            "saturated_share": 0.0, "sih_overrides": {},
            "steps": {"steps": [{}], "median_settled_rmse_m": pos, "median_settled_rmse_truth_m": pos,
                      "median_time_to_0p3m_s": t03}, **extra}


def test_record_ratios_and_acceptance() -> None:
    """Ratios to stock per mission and vehicle; the acceptance names the cells that break it: a quadgen
    loss at 120 ms, a shipped cell worse than stock; a discarded run counts nowhere."""
    runs = [_run("stock", 0.4), _run("cascade", 0.2, t03=1.6), _run("agent+cascade", 0.18),
            _run("stock", 0.4, lag=0.12), _run("cascade", 0.5, lag=0.12, lost=True),
            _run("cascade", 9.9, discarded="estimator lost the position at take-off")]
    rec = build_record(runs, "v1.14.0")
    cells = {(c["controller"], c["vehicle"]["SIH_T_TAU"]): c for c in rec["cells"]}
    assert cells[(SHIPPED, 0.05)]["position_rmse_vs_stock"] == 0.5 and cells[(SHIPPED, 0.05)]["runs"] == 1
    assert cells[(SHIPPED, 0.12)]["position_rmse_vs_stock"] == 1.25
    acc = rec["acceptance"]
    assert not acc["no_quadgen_loss_at_80_120ms"]["holds"]
    assert acc["no_quadgen_loss_at_80_120ms"]["failing_cells"] == ["square {'SIH_T_TAU': 0.12} quadgen_static"]
    assert not acc["shipped_rmse_le_stock_every_cell"]["holds"] and not acc["every_quadgen_run_landed_and_disarmed"][
        "holds"]
    assert acc["shipped_median_ratio"]["value"] == 0.875 and not acc["shipped_median_ratio"]["holds"]
    assert acc["agent_le_static_median"] == {"holds": True, "value": 0.9, "cells": 1, "agent": "quadgen_agent",
                                             "static": SHIPPED}
    assert acc["paper_agent_le_paper_median"]["cells"] == 0     # no paper cell here: not measured
    assert acc["shipped_time_to_0p3m_le_stock"]["holds"]
    good = build_record([_run("stock", 0.4), _run("cascade", 0.2)], None)["acceptance"]
    assert all(v["holds"] for k, v in good.items() if "agent" not in k)
    assert good["reproduction_controllers_lost_control"]["holds"]
    repro = build_record([_run("stock", 0.4, lag=0.08), _run("cascade", 0.2, lag=0.08),
                          _run("agent", 2.0, lag=0.08, lost=True)], None)["acceptance"]
    assert repro["no_quadgen_loss_at_80_120ms"]["holds"]            # the paper's gains are the reproduction
    assert repro["reproduction_controllers_lost_control"]["failing_cells"] == ["square {'SIH_T_TAU': 0.08} paper_agent"]
    paired = build_record([_run("paper", 0.5), _run("agent", 0.4), _run("stock", 0.4)], None)["acceptance"]
    assert paired["paper_agent_le_paper_median"] == {"holds": True, "value": 0.8, "cells": 1, "agent": "paper_agent",
                                                     "static": "paper"}


def test_phase_scored_missions_take_the_phase_figures() -> None:
    """takeoff_land is scored on Hold's tracking of PX4's own setpoint, not on a window it does not have."""
    from quadgen.px4.cells import run_figures

    hold = {"position_rmse_m": 0.07, "position_rmse_truth_m": 0.09, "att_err_rmse_rad": 0.03}
    r = {"mission_name": "takeoff_land", "phase_figures": {"hold": hold}}
    got = run_figures(r)
    assert got["position_rmse_m"] == 0.07 and got["position_rmse_truth_m"] == 0.09 and got["time_to_0p3m_s"] is None
    assert got["att_err_rmse_rad"] == 0.03


# -- the unattended loop ------------------------------------------------------------------------------------
def test_matrix_loop_resumes_and_reflies_a_lost_start(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every run of every cell is flown once and kept in its own file; the record is rewritten after each;
    a run the simulation lost at take-off is kept as discarded and flown again; a second call flies
    nothing; a run file that is gone is flown again."""
    (tmp_path / "m.toml").write_text('runs = 2\nspeed = 4\n[nominal]\nmissions = ["takeoff_land"]\n'
                                     'controllers = ["stock", "cascade"]\n[variants]\nmissions = ["square"]\n'
                                     'controllers = ["stock"]\n[[variant]]\nname = "lag 80 ms"\nlag_s = 0.08\n')
    m = load_matrix(tmp_path / "m.toml", NOMINAL, CONTROLLER_CHOICES)
    flown: list[tuple[str, str, float, float]] = []
    calls = [0]

    def fake_fly(spec, params, window, cfg, workroot, say, plan):  # noqa: ANN001, ANN202
        flown.append((plan.name, spec.gains, spec.motor_lag_s, cfg.speed))
        calls[0] += 1
        lost_start = calls[0] == 1
        takeoff = {"ok": not lost_start, "max_height_m": 0.1 if lost_start else 2.0}
        fs = [{"t": 12.0, "cause": ["local_position_invalid"]}] if lost_start else []
        rec = _run(spec.gains, 0.2, lag=spec.motor_lag_s, name=plan.name, failsafes=fs,
                   mission={"phases": {"takeoff": takeoff}}, checks={"takeoff": not lost_start},
                   achieved_speed=3.9)
        rec["passed"] = not lost_start
        return rec, None
    monkeypatch.setattr(px4run, "fly_run", fake_fly)
    args = SimpleNamespace(keep=tmp_path, speed=None, hold=6.0, instance=0, lock=None)
    tree = SimpleNamespace(stock_build=tmp_path / "stock")
    out = tmp_path / "rec.json"
    code = matrix_run.run_matrix(m, tree, tmp_path / "qg", True, [], load_params(), out, args, "v1.14.0")
    assert code == 0 and len(flown) == 7 and {f[3] for f in flown} == {4.0}
    assert flown[0] == flown[1] == ("takeoff_land", "stock", 0.05, 4.0)
    files = sorted(p.name for p in matrix_run.runs_folder(out).glob("*.json"))
    assert len(files) == 7 and sum("discarded" in f for f in files) == 1
    rec = json.loads(out.read_text())
    assert rec["flown_runs"] == 6 and len(rec["discarded_runs"]) == 1 and rec["median_achieved_speed"] == 3.9
    assert {(c["mission"], c["controller"], c["runs"]) for c in rec["cells"]} == {
        ("takeoff_land", "stock", 2), ("takeoff_land", "quadgen_static", 2), ("square", "stock", 2)}
    assert out.with_suffix(".png").stat().st_size > 1000
    flown.clear()
    assert matrix_run.run_matrix(m, tree, tmp_path / "qg", True, [], load_params(), out, args, None) == 0
    assert flown == []
    gone = next(p for p in matrix_run.runs_folder(out).glob("square*__1.json"))
    gone.unlink()
    matrix_run.run_matrix(m, tree, tmp_path / "qg", True, [], load_params(), out, args, None)
    assert flown == [("square", "stock", 0.08, 4.0)]
    # a kept run an older harness counted, whose stream paused: discarded in its file too, flown again
    starved = next(p for p in matrix_run.runs_folder(out).glob("takeoff_land*stock__0.json"))
    rec = json.loads(starved.read_text())
    rec["mission"]["phases"]["offboard"] = {"stream_max_gap_s": 2.0}
    starved.write_text(json.dumps(rec))
    flown.clear()
    matrix_run.run_matrix(m, tree, tmp_path / "qg", True, [], load_params(), out, args, None)
    assert flown == [("takeoff_land", "stock", 0.05, 4.0)]
    assert "offboard" not in json.loads(starved.read_text())["mission"]["phases"]       # the new run's file
    moved = json.loads(next(matrix_run.runs_folder(out).glob("takeoff_land*stock__0__discarded_re*")).read_text())
    assert "paused 2.0 s" in moved["discarded"]
    flown.clear()
    matrix_run.run_matrix(m, tree, tmp_path / "qg", True, [], load_params(), out, args, None)
    assert flown == [] and json.loads(out.read_text())["flown_runs"] == 6



def test_identification_flight_excites_every_axis() -> None:
    """The ident mission: logged for `quadgen identify` (SDLOG_PROFILE with system identification and high
    rate); its window steps x, y and z and yaw, then circles, starts and ends where it began, and is
    continuous but for the steps (feed-forward of the circle its derivative)."""
    import numpy as np

    from quadgen.px4.missions import SDLOG_PROFILE_IDENT

    plan = MISSIONS["ident"]
    assert plan.px4_params["SDLOG_PROFILE"] == SDLOG_PROFILE_IDENT and SDLOG_PROFILE_IDENT & 8
    w = plan.offboard_window(load_params())
    s = np.linspace(0.0, w.duration, 40001)
    p, v, a, yaw = w.setpoints(s, (1.0, 2.0, -3.0))
    np.testing.assert_allclose(p[0], (1.0, 2.0, -3.0), atol=1e-12)
    np.testing.assert_allclose(p[-1], (1.0, 2.0, -3.0), atol=1e-9)
    span = p.max(axis=0) - p.min(axis=0)
    assert span[0] >= 2.0 and span[1] >= 2.0 and span[2] >= 1.5 and yaw.max() - yaw.min() >= 1.5
    jumps = np.linalg.norm(np.diff(p, axis=0), axis=1) > 0.01
    assert jumps.sum() == 5                                   # the five steps, nothing else
    c0, c1 = w.spans()[1]
    on = (s > c0 + 0.01) & (s < c1 - 0.01)
    ds = s[1] - s[0]
    np.testing.assert_allclose(np.gradient(p[on], ds, axis=0)[1:-1], v[on][1:-1], atol=2e-3)
    assert np.abs(v).max() > 2.0


def test_a_starved_stream_is_the_harness_not_the_controller() -> None:
    """A run whose Offboard stream paused longer than PX4 tolerates was lost to the harness (the machine
    starved it): re-flown, not counted against the controller; a steady stream is the controller's."""
    rec = {"result": "flown", "mission": {"phases": {"takeoff": {"ok": True},
                                                     "offboard": {"stream_max_gap_s": 1.4}}}, "load_1min": 4.9}
    assert "paused 1.4 s" in matrix_run.sim_start_failure(rec)
    rec["mission"]["phases"]["offboard"]["stream_max_gap_s"] = 0.03
    assert matrix_run.sim_start_failure(rec) is None
    rec["mission"]["phases"]["offboard"]["stream_hz"] = 41.0          # steady but slow: the harness's too
    assert "ran at 41.0 Hz" in matrix_run.sim_start_failure(rec)
