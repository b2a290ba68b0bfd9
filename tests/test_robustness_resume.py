"""`quadgen robustness` keeps what it flew: a record after every group (atomic), a Ctrl-C that leaves a
valid record marked partial (never the previous run's), and ``--resume`` that flies only the missing
groups of the same run and refuses, in one line, a folder whose run was configured differently."""

from __future__ import annotations

import json

import pytest

import quadgen.robustness.runner as runner
from quadgen.cli import main


@pytest.fixture(scope="module")
def hop(tmp_path_factory):
    path = tmp_path_factory.mktemp("traj") / "hop.csv"
    path.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n4,1.5,0.5,-1.2,0.4\n6,1.5,0.5,-1.2,0.4\n")
    return str(path)


def _argv(hop, out, *extra):
    return ["robustness", "--quick", "--trajectories", hop, "--conditions", "nominal,sensor_noise,motor_lag50",
            "--mismatches", "none", "--out", str(out), *extra]


def _record(out):
    return json.loads((out / "robustness.json").read_text())


@pytest.fixture
def flown(monkeypatch):
    """Count the groups flown; ``flown.stop_at = k`` makes the k-th group (1-based) a Ctrl-C."""
    real = runner.fly_group
    calls: list[str] = []

    def fly_group(params, condition, trajectory, *args, **kwargs):
        calls.append(condition)
        if len(calls) == getattr(fly_group, "stop_at", 0):
            raise KeyboardInterrupt
        return real(params, condition, trajectory, *args, **kwargs)

    fly_group.calls = calls  # type: ignore[attr-defined]
    monkeypatch.setattr(runner, "fly_group", fly_group)
    return fly_group


@pytest.fixture(scope="module")
def complete(hop, tmp_path_factory):
    """An uninterrupted run: the reference the resumed one must equal."""
    out = tmp_path_factory.mktemp("complete") / "rob"
    assert main(_argv(hop, out)) == 0
    return out


def test_complete_record_says_it_is_complete(complete):
    rec = _record(complete)
    assert rec["partial"] is False and rec["cells_done"] == rec["cells_total"] == 3 and len(rec["cells"]) == 3
    assert (complete / "robustness.png").stat().st_size > 0


def test_ctrl_c_leaves_a_partial_record_and_resume_flies_the_rest(hop, tmp_path, complete, flown, capsys):
    out = tmp_path / "rob"
    flown.stop_at = 3
    assert main(_argv(hop, out)) == 130
    err = capsys.readouterr().err
    assert "2 of 3 cells" in err and "--resume" in err, err
    rec = _record(out)  # valid JSON, marked partial, the two finished groups in it
    assert rec["partial"] is True and rec["cells_done"] == 2 and rec["cells_total"] == 3
    assert [c["condition"] for c in rec["cells"]] == ["nominal", "sensor_noise"]
    assert rec["summary"]["cells"] == 2
    assert not (out / "robustness.png").exists()

    flown.stop_at = 0
    flown.calls.clear()
    assert main(_argv(hop, out, "--resume")) == 0
    assert flown.calls == ["motor_lag50"]  # the finished groups are not flown again
    rec, ref = _record(out), _record(complete)
    assert rec["partial"] is False and rec["cells"] == ref["cells"] and rec["summary"] == ref["summary"]
    assert (out / "robustness.png").stat().st_size > 0

    flown.calls.clear()  # resuming a complete run flies nothing and rewrites the same cells
    assert main(_argv(hop, out, "--resume")) == 0
    assert flown.calls == [] and _record(out)["cells"] == ref["cells"]


def test_a_new_run_replaces_the_previous_record_at_once(hop, tmp_path, complete, flown, capsys):
    """Ctrl-C in the first group of a new run: the folder no longer shows the old complete record."""
    out = tmp_path / "rob"
    out.mkdir()
    for name in ("robustness.json", "robustness.png"):
        (out / name).write_bytes((complete / name).read_bytes())
    flown.stop_at = 1
    assert main(_argv(hop, out)) == 130
    rec = _record(out)
    assert rec["partial"] is True and rec["cells_done"] == 0 and rec["cells"] == [] and rec["summary"] is None
    assert not (out / "robustness.png").exists()
    capsys.readouterr()


@pytest.mark.parametrize(("change", "needle"), [
    (["--seeds", "3"], "seeds"),
    (["--static", "quadgen/data/static_nominal.toml"], "static"),
    (["--no-guard"], "guard"),
])
def test_resume_refuses_another_configuration(hop, tmp_path, complete, flown, capsys, change, needle):
    out = tmp_path / "rob"
    out.mkdir()
    (out / "robustness.json").write_bytes((complete / "robustness.json").read_bytes())
    before = (out / "robustness.json").read_bytes()
    assert main(_argv(hop, out, "--resume", *change)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("quadgen robustness: error: --resume:"), err
    assert needle in err and flown.calls == []
    assert (out / "robustness.json").read_bytes() == before


@pytest.mark.parametrize("content", [None, "not json\n", '{"cells": []}\n'])
def test_resume_needs_a_resumable_record(hop, tmp_path, flown, capsys, content):
    out = tmp_path / "rob"
    out.mkdir()
    if content is not None:
        (out / "robustness.json").write_text(content)
    assert main(_argv(hop, out, "--resume")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--resume" in err and "robustness.json" in err, err
    assert flown.calls == []
