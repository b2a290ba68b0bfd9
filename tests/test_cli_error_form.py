"""One form for every command's user error: a single stderr line ``quadgen CMD: error: ...``, exit 2.

The commands come from the dispatcher's registry (:data:`quadgen.cli.COMMANDS`), so a command added
later is checked too.  Then the cases that used to break the form: linearize and certify (``error:
...`` without the command), sweep (the sweep file's path twice), the log window (``--to None``, a
negative ``--from``), and ``quadgen`` with no command (help on stdout).
"""

from __future__ import annotations

import json

import pytest

from quadgen.cli import COMMANDS
from tests.helpers import run_cli


def _one_error_line(capsys, argv, command: str) -> str:
    rc, _, err = run_cli(capsys, argv)
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, (argv, rc, err)
    assert len(lines) == 1, (argv, err)
    assert lines[0].startswith(f"quadgen {command}: error: "), (argv, lines[0])
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_unknown_option(capsys, tmp_path, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    line = _one_error_line(capsys, [command, "--no-such-option"], command)
    assert "--no-such-option" in line or "required" in line, line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv", [
    ["simulate", "--seed", "-1"], ["train", "--episodes", "0"], ["evaluate", "--seeds", "lots"],
    ["optimize-gains", "--popsize", "1"], ["robustness", "--seeds", "0"], ["sweep", "x.toml", "--max-concurrent", "-1"],
    ["replay", "x.ulg", "--seed", "lots"], ["identify", "x.ulg", "--window", "lots"],
])
def test_bad_value(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    line = _one_error_line(capsys, argv, argv[0])
    assert next(a for a in argv if a.startswith("--")) in line, line


@pytest.mark.parametrize(("argv", "needle"), [
    (["linearize", "--action", "1,2"], "5 comma-separated"),
    (["linearize", "--at", "loop"], "invalid choice"),
    (["linearize", "--no-such-option"], "--no-such-option"),
    (["certify", "--grid", "99"], "K <= 12"),
    (["certify", "--at", "loop"], "unknown trim point"),
])
def test_linearize_and_certify_name_the_command(capsys, argv, needle):
    line = _one_error_line(capsys, argv, argv[0])
    assert needle in line and "quadgen linearize: error: quadgen" not in line, line


def test_sweep_names_the_file_once(capsys, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "x"\nbogus = 1\n')
    line = _one_error_line(capsys, ["sweep", str(path), "--dry-run"], "sweep")
    assert line.count(str(path)) == 1 and "unknown key 'bogus'" in line, line
    line = _one_error_line(capsys, ["sweep", str(path), "--max-concurrent", "-1"], "sweep")
    assert "--max-concurrent" in line


LOG = "tests/data/px4_sih_stock.ulg"


@pytest.mark.parametrize("command", ["log", "replay", "identify"])
@pytest.mark.parametrize(("window", "needle", "absent"), [
    (["--from", "100"], "--from 100 s", "None"),
    (["--to", "0"], "--to", "None"),
    (["--from", "-5"], "--from", None),
    (["--to", "-1"], "--to", None),
    (["--from", "5", "--to", "2"], "must be after", None),
    (["--from", "3", "--to", "3"], "must be after", None),
])
def test_log_windows(capsys, command, window, needle, absent):
    line = _one_error_line(capsys, [command, LOG, *window], command)
    assert needle in line, line
    if absent is not None:
        assert absent not in line, line


def test_no_command_prints_the_usage_and_a_hint_to_stderr(capsys):
    rc, out, err = run_cli(capsys, [])
    assert rc == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 2 and lines[0].startswith("usage: quadgen") and "quadgen --help" in lines[1], err
    rc, out, err = run_cli(capsys, ["--help"])
    assert rc == 0 and "selfcheck" in out and err == ""


def test_selfcheck_json(capsys):
    rc, out, _ = run_cli(capsys, ["selfcheck", "--json"])
    assert rc == 0
    rec = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    trim = rec["hover_trim"]
    assert [round(t, 4) for t in trim["thrust_N"]] == [2.943] * 4 and round(trim["pwm_us"][0], 1) == 1349.1
    assert set(rec["attitude_poles"]) == {"roll", "pitch", "yaw"}
    for poles in rec["attitude_poles"].values():
        assert all({"z_real", "z_imag", "s_real", "s_imag", "abs_z"} <= set(p) and p["abs_z"] < 1 for p in poles)
    assert rec["units"]["thrust_N"] == "N" and rec["stable"] is True
    rc, text, _ = run_cli(capsys, ["selfcheck"])
    assert rc == 0 and "2.9430 N" in text and "1349.1 us" in text
