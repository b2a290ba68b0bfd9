"""Conditions that change during a PX4 flight (quadgen/px4/changes.py): SIH parameters set in flight by
MAVLink PARAM_SET at their times, ramps as steps, in the matrix and the run's checks; without PX4 (the
mission's link replaced by a recorder)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from quadgen.model.params import load_params
from quadgen.px4 import mission as px4mission
from quadgen.px4 import run as px4run
from quadgen.px4.cells import CONTROLLER_CHOICES, cells
from quadgen.px4.changes import RAMP_STEP_S, ChangeError, ParamChange, merged_schedule, parse_change
from quadgen.px4.matrix import MatrixError, load_matrix
from quadgen.px4.vehicle import sih_vehicle

NOMINAL = sih_vehicle(load_params(), 0.05)


def test_parse_and_schedule() -> None:
    """A step is one PARAM_SET per parameter at its time; a ramp is linear steps every RAMP_STEP_S from
    the value the earlier changes left to the target, the last exactly at the target."""
    step = parse_change("10:SIH_MASS=1.56,sih_kdv=0.1")
    assert step == ParamChange(10.0, (("SIH_MASS", 1.56), ("SIH_KDV", 0.1)))
    assert step.schedule(NOMINAL) == [(10.0, "SIH_MASS", 1.56), (10.0, "SIH_KDV", 0.1)]
    sag = parse_change("5+2:SIH_T_MAX=7.0")
    sched = sag.schedule({"SIH_T_MAX": 8.0})
    assert len(sched) == int(2 / RAMP_STEP_S) and sched[-1] == (7.0, "SIH_T_MAX", 7.0)
    assert [round(v, 6) for _, _, v in sched] == [7.75, 7.5, 7.25, 7.0]
    both = merged_schedule((sag, parse_change("1:SIH_T_MAX=9.0")), {"SIH_T_MAX": 8.0})
    assert both[0] == (1.0, "SIH_T_MAX", 9.0) and both[1][2] == pytest.approx(8.5)   # the ramp starts from 9
    assert sag.label == "5+2:SIH_T_MAX=7"


@pytest.mark.parametrize("text, msg", [
    ("SIH_MASS=1", "AT"), ("x:SIH_MASS=1", "AT"), ("5:", "NAME=VALUE"), ("5:SIH_MASS", "NAME=VALUE"),
    ("5:SIH_MASS=big", "NAME=VALUE"), ("5:SIH_L_ROLL=0.2", "one of"), ("5:SIH_MASS=0", "positive"),
    ("-1:SIH_MASS=1", ">= 0"), ("5+-2:SIH_MASS=1", ">= 0"), ("5:SIH_KDV=-1", ">= 0"), ("5:SIH_T_TAU=0.001", "0.002"),
    ("5:SIH_MASS=nan", "finite")])
def test_a_bad_change_is_one_line(text: str, msg: str) -> None:
    with pytest.raises(ChangeError, match=msg):
        parse_change(text)


class _Link:
    """The ground side of the mission with PX4 replaced: records what would be sent."""

    def __init__(self) -> None:
        self.sysid, self.t_boot, self.sent = 1, 0.0, []

    def now(self, speed: float) -> float:
        return self.t_boot

    def pump(self, wait_s: float = 0.0) -> None:
        self.t_boot += 0.1

    def param_set(self, name: str, value: float) -> None:
        self.sent.append((round(self.t_boot, 1), name, value))


def test_the_mission_sends_each_change_at_its_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """Nothing before the take-off reached its height; then each PARAM_SET when its time comes (PX4's
    clock), the ramp's steps in order, none twice."""
    link = _Link()
    monkeypatch.setattr(px4mission.Link, "open", classmethod(lambda cls, instance: link))
    cfg = px4mission.MissionConfig(param_schedule=tuple(merged_schedule(
        (parse_change("1:SIH_MASS=1.5"), parse_change("2+1:SIH_T_MAX=8.0")), NOMINAL)))
    m = px4mission.Mission(SimpleNamespace(alive=lambda: True), None, cfg, say=lambda s: None)
    m.sleep(3.0)
    assert link.sent == [] and m.changes_sent == []
    m._t_changes = link.t_boot                      # take-off reached its height now
    t0 = link.t_boot
    m.sleep(4.0)
    names = [n for _, n, _ in link.sent]
    assert names == ["SIH_MASS"] + ["SIH_T_MAX"] * 2
    assert link.sent[0][0] == pytest.approx(t0 + 1.0, abs=0.11)
    assert link.sent[-1] == (pytest.approx(t0 + 3.0, abs=0.11), "SIH_T_MAX", 8.0)
    assert [c["at_s"] for c in m.changes_sent] == [1.0, 2.5, 3.0] and not m._schedule


def test_changes_in_the_matrix_and_the_record(tmp_path: Path) -> None:
    """A variant's changes (scale of the nominal value, or set) reach its runs; the run's checks ask that
    every change was sent and echoed; cells keep runs with changes apart."""
    f = tmp_path / "m.toml"
    base = ('[nominal]\nmissions = ["square"]\ncontrollers = ["stock"]\n[variants]\nmissions = ["square"]\n'
            'controllers = ["stock"]\n')
    f.write_text(base + '[[variant]]\nname = "payload"\nchanges = [{ at_s = 8, scale = { SIH_MASS = 1.3 } }, '
                        '{ at_s = 12, ramp_s = 4, set = { SIH_T_TAU = 0.08 } }]\n')
    m = load_matrix(f, NOMINAL, CONTROLLER_CHOICES)
    payload = next(c.variant for c in m.cells if c.variant.name == "payload")
    assert payload.changes[0].values == (("SIH_MASS", pytest.approx(1.3 * NOMINAL["SIH_MASS"])),)
    assert payload.changes[1] == ParamChange(12.0, (("SIH_T_TAU", 0.08),), 4.0)
    for bad, msg in (('[{ scale = { SIH_MASS = 2 } }]', "at_s"), ('[{ at_s = 1, set = { SIH_FOO = 1 } }]', "SIH_FOO"),
                     ('[{ at_s = 1 }]', "at least one")):
        f.write_text(base + f'[[variant]]\nname = "x"\nchanges = {bad}\n')
        with pytest.raises(MatrixError, match=msg):
            load_matrix(f, NOMINAL, CONTROLLER_CHOICES)
    rec = {"result": "flown", "takeoff": True, "failsafes": [], "disarmed_in_air": False, "lost_control": False,
           "landed_and_disarmed": True, "changes": ["8:SIH_MASS=1.56"],
           "mission": {"phases": {"takeoff": {"ok": True}, "hold": {"ok": True}, "land": {"ok": True}},
                       "param_changes_unsent": 0, "param_changes_echoed": {"SIH_MASS": True}}}
    assert px4run.checks(rec, px4run.MISSIONS["takeoff_land"])["changes_applied"]
    rec["mission"]["param_changes_echoed"] = {"SIH_MASS": False}
    assert not px4run.checks(rec, px4run.MISSIONS["takeoff_land"])["changes_applied"]
    runs = [{"gains": "stock", "motor_lag_s": 0.05, "mission_name": "square", "changes": ch, "sih_overrides": {}}
            for ch in ([], ["8:SIH_MASS=1.56"])]
    got = cells({"runs": runs})
    assert len(got) == 2 and {c["vehicle"].get("changes") for c in got} == {None, "8:SIH_MASS=1.56"}
