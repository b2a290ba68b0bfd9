"""PX4's attitude autotuner as a comparison (quadgen/px4/autotune.py, the ``autotune`` phase of
quadgen/px4/mission.py), without PX4: the phase against a scripted PX4 that answers
DO_AUTOTUNE_ENABLE as mavlink_receiver.cpp does, the run's checks, the .params file it writes and
reads back, and one-line errors for a bad file or a missing one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from quadgen.model.params import load_params
from quadgen.px4 import run as px4run
from quadgen.px4.autotune import (
    AUTOTUNE_GAINS,
    AutotuneError,
    autotune_result,
    read_autotuned,
    stage,
    tuned_text,
)
from quadgen.px4.mission import Mission
from quadgen.px4.missions import MISSIONS

DEFAULTS = {name: 0.15 for name in AUTOTUNE_GAINS}
TUNED = {name: 0.1 + 0.001 * i for i, name in enumerate(AUTOTUNE_GAINS)}
ACCEPTED, FAILED, IN_PROGRESS = 0, 4, 5


class _Px4Link:
    """The MAVLink side of a PX4 whose tuner walks through ``script``: one (result, progress) answer
    per DO_AUTOTUNE_ENABLE received."""

    def __init__(self, script: list[tuple[int, int]]) -> None:
        self.mavlink = SimpleNamespace(MAV_CMD_DO_AUTOTUNE_ENABLE=212, MAV_RESULT_ACCEPTED=ACCEPTED,
                                       MAV_RESULT_FAILED=FAILED, MAV_RESULT_UNSUPPORTED=3)
        self.script, self.sent = list(script), 0
        self.acks: dict[int, int] = {}
        self.ack_progress: dict[int, int] = {}
        self.armed, self.mode = True, "LOITER"

    def command(self, cmd: int, params: list[float]) -> None:
        assert cmd == 212 and params[0] == 1.0
        self.sent += 1
        result, progress = self.script.pop(0) if self.script else (IN_PROGRESS, 20)
        self.acks[cmd], self.ack_progress[cmd] = result, progress


class _ScriptedMission(Mission):
    """Mission with PX4's clock advanced by the waits themselves (no socket, no PX4)."""

    def __init__(self, link: _Px4Link) -> None:
        self.link, self.clock, self.say = link, 100.0, lambda s: None

    def t(self) -> float:
        return self.clock

    def wait(self, cond, sim_s: float) -> bool:  # noqa: ANN001
        if cond():
            return True
        self.clock += sim_s
        return cond()


def _tune(script: list[tuple[int, int]]) -> tuple[bool, dict, _Px4Link]:
    link = _Px4Link(script)
    ph: dict = {}
    ok = _ScriptedMission(link)._autotune(ph)
    return ok, ph["autotune"], link


def test_the_phase_follows_the_tuner_to_its_gains() -> None:
    """Roll, pitch, yaw, then "wait for disarm" (MC_AT_APPLY 1): converged, every stage with its time,
    and no command sent after PX4 said so (a command to an idle tuner would start it again)."""
    script = [(IN_PROGRESS, 0)] * 2 + [(IN_PROGRESS, 20)] * 6 + [(IN_PROGRESS, 40)] * 6 + [(IN_PROGRESS, 60)] * 6 \
        + [(IN_PROGRESS, 95)]
    ok, rec, link = _tune(script)
    assert ok and rec["outcome"] == "converged" and link.sent == len(script)
    assert [s["stage"] for s in rec["stages"]] == ["init", "roll", "pitch", "yaw", "wait_for_disarm"]
    assert rec["stages"][1]["t"] < rec["stages"][2]["t"] and rec["t_end"] > rec["t_start"]


@pytest.mark.parametrize("script, outcome, last", [
    ([(IN_PROGRESS, 20)] * 3 + [(IN_PROGRESS, 40)] * 3 + [(IN_PROGRESS, 60)] * 3 + [(FAILED, 0)], "failed", "yaw"),
    ([(3, 0)], "unsupported", None),
    ([(IN_PROGRESS, 20)] * 1000, "timeout", "roll"),
])
def test_a_tuner_that_does_not_converge_is_reported(script: list, outcome: str, last: str | None) -> None:
    ok, rec, link = _tune(script)
    assert not ok and rec["outcome"] == outcome and rec["last_stage"] == last
    if outcome == "failed":
        assert link.sent == len(script)       # nothing more once it failed


def test_leaving_hold_ends_the_phase() -> None:
    link = _Px4Link([(IN_PROGRESS, 20)] * 50)
    m = _ScriptedMission(link)
    m.sleep = lambda s: setattr(link, "mode", "LAND")  # type: ignore[method-assign]
    ph: dict = {}
    assert not m._autotune(ph) and ph["autotune"]["outcome"].startswith("left Hold (LAND")


def _run(outcome: str, after: dict | None) -> dict:
    phases = {"takeoff": {"ok": True}, "land": {"ok": True},
              "autotune": {"ok": outcome == "converged", "outcome": outcome, "last_stage": "yaw",
                           "t_start": 20.0, "t_end": 45.0}}
    return {"result": "flown", "takeoff": True, "failsafes": [], "disarmed_in_air": False, "lost_control": False,
            "landed_and_disarmed": True,
            "mission": {"phases": phases, "params_before": DEFAULTS, "params_after": after}}


def test_checks_and_the_params_file(tmp_path: Path) -> None:
    """A run passes when the tuner converged and PX4 wrote new gains on disarm; the first such run's
    gains are the .params file, which reads back the same; none converged: no file, said why."""
    plan = MISSIONS["autotune"]
    assert plan.px4_params["MC_AT_EN"] == 1 and plan.mission_config(
        load_params(), 6.0, 4.0, 0).read_params == AUTOTUNE_GAINS
    good, unchanged, failed = _run("converged", TUNED), _run("converged", DEFAULTS), _run("failed", DEFAULTS)
    assert all(px4run.checks(good, plan).values())
    assert not px4run.checks(unchanged, plan)["autotuned_gains_written"]
    assert not px4run.checks(failed, plan)["autotune"]
    out = tmp_path / "tuned.params"
    res = autotune_result([failed, good], out, {"SIH_MASS": 2.5})
    assert res["converged_runs"] == 1 and res["file"] == str(out) and res["runs"][0]["last_stage"] == "yaw"
    back = read_autotuned(out)
    assert back == pytest.approx(TUNED, rel=1e-8) and "SIH_MASS=2.5" in out.read_text()
    none = autotune_result([failed], tmp_path / "none.params", {})
    assert none["file"] is None and "did not converge: failed (last stage yaw)" in none["summary"]
    assert not (tmp_path / "none.params").exists()
    assert stage(60) == "yaw" and stage(None) == "none" and stage(7) == "unknown(7)"


@pytest.mark.parametrize("edit, msg", [
    (lambda t: t.replace("MC_ROLL_P", "MC_ROLL_Q"), "MC_ROLL_Q is not an autotuned gain"),
    (lambda t: t.replace("\t0.104\t", "\tnan\t"), "not a usable gain"),
    (lambda t: t.replace("\t0.104\t", "\tabc\t"), "is not a number"),
    (lambda t: "\n".join(ln for ln in t.splitlines() if "MC_YAW_P" not in ln), "missing MC_YAW_P"),
    (lambda t: t + "1 1 MC_ROLL_P\n", "not a QGroundControl parameter line"),
])
def test_a_bad_params_file_is_one_error(tmp_path: Path, edit, msg: str) -> None:  # noqa: ANN001
    f = tmp_path / "t.params"
    f.write_text(edit(tuned_text(TUNED, "x")))
    with pytest.raises(AutotuneError, match=msg):
        read_autotuned(f)
    with pytest.raises(AutotuneError, match="cannot read"):
        read_autotuned(tmp_path / "gone.params")


def test_cli_stock_autotune_needs_its_file(tmp_path: Path) -> None:
    fake = tmp_path / "px4tree"
    (tmp_path / "ok.params").write_text(tuned_text(TUNED, "x"))
    for args, msg in ((["--controller", "stock_autotune"], "flies the gains of --autotuned FILE"),
                      (["--controller", "stock_autotune", "--autotuned", str(tmp_path / "x")], "cannot read"),
                      (["--mission", "square", "--autotune-out", str(tmp_path / "t.params")],
                       "--autotune-out is for --mission autotune"),
                      (["--controller", "stock_autotune", "--autotuned", str(tmp_path / "ok.params")],
                       "not a px4-tree")):
        p = subprocess.run([sys.executable, "-m", "quadgen.cli", "px4", "--px4", str(fake), *args],
                           capture_output=True, text=True, timeout=120)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and msg in lines[0], p.stderr


def test_an_exported_set_is_checked_before_it_is_built(tmp_path: Path) -> None:
    """--generated DIR must hold an exported C set; the module build's configure argument names it last,
    so it wins over the package's; a --no-build flight refuses a build compiled from another set."""
    from quadgen.px4.tree import EXPORTED_C, TreeError, built_from, generated_args, module_cmake_args

    with pytest.raises(TreeError, match="is not an exported C set"):
        generated_args(tmp_path)
    for f in EXPORTED_C:
        (tmp_path / f).write_text("x")
    args = (*module_cmake_args(), *generated_args(tmp_path))
    assert built_from(args) == str(tmp_path.resolve()) and built_from(()) is None
    assert generated_args(None) == ()
    p = subprocess.run([sys.executable, "-m", "quadgen.cli", "px4", "--px4", str(tmp_path / "t"), "--generated",
                        str(tmp_path / "none")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


def test_no_build_refuses_a_module_compiled_from_other_c(tmp_path: Path) -> None:
    from quadgen.px4.benchmark import build_module
    from quadgen.px4.tree import EXPORTED_C, TreeError, module_cmake_args

    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "px4").write_text("")
    other = tmp_path / "exported"
    other.mkdir()
    for f in EXPORTED_C:
        (other / f).write_text("x")
    stamp = ["px4_sitl_default", "px4_app", *module_cmake_args()]
    tree = SimpleNamespace(config_stamp=lambda d: stamp)
    a = SimpleNamespace(no_build=True, generated=None, lock=None)
    assert build_module(tree, tmp_path, a, print)[0]                 # built from the package's C: flown
    with pytest.raises(TreeError, match="was compiled from"):
        build_module(tree, tmp_path, SimpleNamespace(no_build=True, generated=other, lock=None), print)
