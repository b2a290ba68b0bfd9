"""Faults in PX4 SITL + SIH (quadgen/px4/faults.py): the fault missions, their injection by the
harness, their checks and the record of the fault matrix (the flights: bench/results/px4_faults.json)."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from quadgen.model.params import load_params
from quadgen.px4 import mission as pm
from quadgen.px4.cells import CONTROLLER_CHOICES
from quadgen.px4.faults import CONTEXTS, FAULTS, NOT_INJECTABLE
from quadgen.px4.faults_record import fault_rows, faults_record
from quadgen.px4.matrix import load_matrix
from quadgen.px4.missions import MISSIONS, MissionPlan, MissionPlanError, fault_mission
from quadgen.px4.run import checks
from quadgen.px4.vehicle import sih_vehicle

FAULT_MATRIX = Path(__file__).resolve().parents[1] / "quadgen" / "data" / "px4_faults.toml"


def test_the_issue_s_faults_are_there_and_what_sih_cannot_do_is_said():
    assert {"gps", "mag", "baro", "datalink", "battery"} <= set(FAULTS)
    assert {"accel", "gyro", "motor"} <= set(NOT_INJECTABLE)
    assert set(FAULTS).isdisjoint(NOT_INJECTABLE)
    assert FAULTS["datalink"].cut_link and FAULTS["datalink"].gcs_heartbeat
    assert FAULTS["datalink"].px4_params["NAV_DLL_ACT"] == 2
    assert FAULTS["battery"].px4_params["SYS_FAILURE_EN"] == 1 and FAULTS["battery"].commands


@pytest.mark.parametrize("fault", sorted(FAULTS))
@pytest.mark.parametrize("context", sorted(CONTEXTS))
def test_every_fault_mission_flies_its_fault_in_its_phase(fault, context):
    plan = MISSIONS[f"fault_{fault}_{context}"]
    phase, after = CONTEXTS[context]
    assert plan.fault == fault and phase in plan.phases and plan.phases[-1] == "land"
    cfg = plan.mission_config(load_params(None), hold_s=6.0, speed=4.0, instance=0)
    assert cfg.fault is FAULTS[fault] and cfg.fault_phase == phase and cfg.fault_after_s == after
    for k, v in FAULTS[fault].px4_params.items():
        assert plan.px4_params[k] == v
    if phase == "hold":                     # long enough for PX4's failsafe to act within Hold
        assert cfg.hold_s > after + 10


def test_a_fault_mission_must_have_the_phase_of_its_context():
    with pytest.raises(MissionPlanError):
        MissionPlan("x", "", ("takeoff", "hold", "land"), fault="gps", fault_context="manoeuvre")
    with pytest.raises(MissionPlanError):
        MissionPlan("x", "", ("takeoff", "hold", "land"), fault="nope", fault_context="hover")
    assert fault_mission("gps", "hover").name == "fault_gps_hover"


def test_the_shipped_fault_matrix_loads():
    m = load_matrix(FAULT_MATRIX, sih_vehicle(load_params(None), 0.05), CONTROLLER_CHOICES)
    missions = {c.mission for c in m.cells}
    assert missions == {f"fault_{f}_{c}" for f in FAULTS for c in CONTEXTS}
    assert {c.controller for c in m.cells} == {"stock", "cascade"}


class _Link:
    def __init__(self):
        self.mode, self.sysid, self.armed = "LOITER", 1, True


class _Px4:
    def __init__(self):
        self.lines = []

    def pxh(self, line, strict=True):
        self.lines.append(line)
        return {"cmd": line, "rc": 0, "output": "", "ok": True}


def _mission(fault, phase="hold"):
    m = pm.Mission.__new__(pm.Mission)
    m.cfg = pm.MissionConfig(fault=FAULTS[fault], fault_phase=phase, fault_after_s=4.0, speed=4.0)
    m.link, m.px4, m.say = _Link(), _Px4(), lambda s: None
    m.phase, m._phase_t0, m.fault_rec, m._link_cut, m._fault_thread = phase, 10.0, None, False, None
    m.stream = lambda t: None
    m.now = 0.0
    m.t = lambda: m.now
    return m


def test_the_fault_is_injected_once_after_its_time_in_its_phase():
    m = _mission("gps")
    m.now = 13.9
    m._maybe_inject()
    assert m.fault_rec is None                        # 3.9 s into the phase: not yet
    m.now = 14.0
    m._maybe_inject()
    m._fault_thread.join(5)
    assert m.fault_rec["fault"] == "gps" and m.fault_rec["mode_before"] == "LOITER"
    assert m.px4.lines == ["sensor_gps_sim stop"]
    m.now = 20.0
    m._maybe_inject()
    assert m.px4.lines == ["sensor_gps_sim stop"]     # once
    assert isinstance(m._fault_thread, threading.Thread)


def test_a_fault_of_another_phase_waits_and_a_link_cut_stops_the_stream():
    m = _mission("datalink", phase="offboard")
    m.phase = "hold"
    m.now = 100.0
    m._maybe_inject()
    assert m.fault_rec is None
    m.phase = "offboard"
    m._maybe_inject()
    assert m._link_cut and m.stream is None and m.px4.lines == []


def _run(controller, lost=False, landed=True, fault="gps", context="hover", tilt=5.0, failsafes=None, modes=None):
    return {"mission_name": f"fault_{fault}_{context}", "gains": controller, "lost_control": lost,
            "landed_and_disarmed": landed, "max_tilt_deg": tilt, "passed": landed and not lost,
            "failsafes": failsafes if failsafes is not None else
            [{"t": 31.0, "nav_state": "DESCEND", "cause": ["local_position_invalid"]}],
            "mission": {"phases": {"fault": {"t": 30.0, "modes_after": modes or ["LAND"]}}}}


def test_record_rows_and_failsafe_from_the_ulog_after_the_fault():
    early = {"t": 5.0, "nav_state": "AUTO_LOITER", "cause": ["before the fault"]}
    late = {"t": 30.2, "nav_state": "DESCEND", "cause": ["local_position_invalid"]}
    runs = [_run("stock"), _run("stock", tilt=7.0), _run("cascade", failsafes=[early, late]),
            _run("cascade") | {"discarded": "harness"}]
    rows = {(r["controller"]): r for r in fault_rows(runs)}
    assert rows["stock"]["runs"] == 2 and rows["stock"]["max_tilt_deg"] == 7.0
    assert rows["quadgen"]["runs"] == 1 and rows["quadgen"]["controller_flown"] == "cascade"
    assert rows["quadgen"]["failsafe"] == "DESCEND (local_position_invalid)"       # not the one before
    no_ulog = fault_rows([_run("stock", failsafes=[], modes=["RTL", "LAND"])])[0]
    assert no_ulog["failsafe"] == "RTL -> LAND"


def test_acceptance_quadgen_must_survive_what_stock_survives():
    ok = faults_record([_run("stock"), _run("cascade")], "v1.14.0")
    assert ok["acceptance"]["quadgen_survives_every_fault_stock_survives"]["holds"]
    bad = faults_record([_run("stock"), _run("cascade", lost=True)], "v1.14.0")
    assert not bad["acceptance"]["quadgen_survives_every_fault_stock_survives"]["holds"]
    both_fail = faults_record([_run("stock", landed=False), _run("cascade", landed=False)], "v1.14.0")
    assert both_fail["acceptance"]["quadgen_survives_every_fault_stock_survives"]["holds"]   # stock did not either
    assert set(ok) >= {"px4", "faults", "not_injectable", "acceptance"}


def test_fault_run_checks_ask_for_the_landing_not_the_phases():
    plan = MISSIONS["fault_gps_hover"]
    rec = _run("cascade") | {"result": "flown", "takeoff": True, "disarmed_in_air": False}
    out = checks(rec, plan)
    assert out == {"takeoff": True, "fault_injected": True, "no_disarm_in_air": True, "no_loss_of_control": True,
                   "landed_and_disarmed": True}
    assert not all(checks(rec | {"lost_control": True}, plan).values())
