"""Every subcommand against each class of bad path: one line on stderr, a non-zero exit, no traceback,
nothing half-written, the previous results intact.

Classes: an input that is a folder, an input that is missing, an output that exists as the wrong kind
(a file where a folder goes, or the reverse), an unwritable output (under /proc, which refuses new
files even to root), and a full disk (ENOSPC injected into every ``os.write`` on a file under the test's
folder: the atomic writer sends every byte through ``os.write``).  Outputs are checked before the long
work, so each of these cases fails in well under a second.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np
import pytest

from quadgen.cli import main
from tests.helpers import run_cli

# ----------------------------------------------------------------------------------------- helpers


def _snapshot(folder: Path) -> dict[str, tuple[int, bytes]]:
    """Every file under ``folder`` (hidden ones included) with its size and content."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = (p.stat().st_size, p.read_bytes())
    return out



def _fails_cleanly(capsys, argv, root: Path, needle: str | None = None) -> str:
    before = _snapshot(root)
    rc, _, err = run_cli(capsys, argv)
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("note: ")]
    assert rc not in (0, None), (argv, rc, err)
    assert "Traceback" not in err, err
    assert len(lines) == 1 and "error" in lines[0], (argv, err)
    if needle is not None:
        assert needle in lines[0], (needle, lines[0])
    after = _snapshot(root)
    assert after == before, (argv, sorted(set(after) ^ set(before)))  # nothing written, nothing changed
    return lines[0]


# --------------------------------------------------------------------------------- bad input paths

#: (name, argv with {P} for the bad input and {OUT} for a fresh output folder)
INPUTS = [
    ("selfcheck --params", ["selfcheck", "--params", "{P}"]),
    ("codegen --params", ["codegen", "--check", "--params", "{P}"]),
    ("simulate --params", ["simulate", "--params", "{P}", "--out", "{OUT}"]),
    ("simulate --gains", ["simulate", "--gains", "{P}", "--out", "{OUT}"]),
    ("simulate --trajectory", ["simulate", "--trajectory", "{P}", "--out", "{OUT}"]),
    ("train --config", ["train", "--config", "{P}", "--out", "{OUT}"]),
    ("train --params", ["train", "--params", "{P}", "--out", "{OUT}"]),
    ("train --init-gains", ["train", "--init-gains", "{P}", "--out", "{OUT}"]),
    ("evaluate CHECKPOINT", ["evaluate", "{P}", "--out", "{OUT}"]),
    ("evaluate --static", ["evaluate", "--static", "{P}", "--out", "{OUT}"]),
    ("evaluate --params", ["evaluate", "--params", "{P}", "--out", "{OUT}"]),
    ("evaluate --trajectory", ["evaluate", "--trajectory", "{P}", "--out", "{OUT}"]),
    ("optimize-gains --params", ["optimize-gains", "--params", "{P}", "--out", "{OUT}/g.toml"]),
    ("export CHECKPOINT", ["export", "{P}", "--out", "{OUT}"]),
    ("sitl CHECKPOINT", ["sitl", "{P}"]),
    ("sitl --params", ["sitl", "--params", "{P}"]),
    ("linearize --params", ["linearize", "--params", "{P}"]),
    ("linearize --gains", ["linearize", "--gains", "{P}"]),
    ("certify --params", ["certify", "--params", "{P}"]),
]


def _fill(argv, **paths) -> list[str]:
    return [a.format(**paths) for a in argv]


@pytest.mark.parametrize("kind", ["folder", "missing"])
@pytest.mark.parametrize(("name", "argv"), INPUTS, ids=[n for n, _ in INPUTS])
def test_bad_input_path(capsys, tmp_path, kind, name, argv):
    bad = tmp_path / "input.csv"  # .csv: a trajectory path is a file name ending in .csv
    if kind == "folder":
        bad.mkdir()
        (bad / "inside.txt").write_text("x")
    line = _fails_cleanly(capsys, _fill(argv, P=bad, OUT=tmp_path / "out"), tmp_path)
    assert str(bad) in line or "input.csv" in line, line
    if kind == "folder":
        assert "folder" in line or "directory" in line, line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["missing", "file", "empty folder"])
def test_resume_needs_a_run(capsys, tmp_path, kind):
    out = tmp_path / "run"
    if kind == "file":
        out.write_text("not a run\n")
    elif kind == "empty folder":
        out.mkdir()
    line = _fails_cleanly(capsys, ["train", "--resume", "--out", str(out)], tmp_path)
    assert "last.pt" in line and ("no such file" in line or "is a folder" in line or "not a folder" in line), line


# -------------------------------------------------------------------------------- bad output paths

#: (name, argv with {OUT}; whether OUT is a file (True) or a folder (False))
OUTPUTS = [
    ("simulate --out", ["simulate", "--out", "{OUT}"], False),
    ("simulate --controller-log", ["simulate", "--out", "{OUT}", "--controller-log"], False),
    ("evaluate --out", ["evaluate", "--out", "{OUT}"], False),
    ("train --out", ["train", "--out", "{OUT}", "--no-progress"], False),
    ("optimize-gains --out", ["optimize-gains", "--out", "{OUT}"], True),
    ("export --out", ["export", "--out", "{OUT}"], False),
    ("run --out", ["run", "--out", "{OUT}"], False),
]
_IDS = [n for n, _, _ in OUTPUTS]


@pytest.mark.parametrize(("name", "argv", "is_file"), OUTPUTS, ids=_IDS)
def test_output_of_the_wrong_kind(capsys, tmp_path, name, argv, is_file):
    """A folder output that is an existing file (or a file output that is an existing folder)."""
    out = tmp_path / "result"
    if is_file:
        out.mkdir()
        (out / "previous.toml").write_text("[gains]\n")
    else:
        out.write_text("previous results\n")
    _fails_cleanly(capsys, _fill(argv, OUT=out), tmp_path, needle=str(out))


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc (Linux)")
@pytest.mark.parametrize(("name", "argv", "is_file"), OUTPUTS, ids=_IDS)
def test_unwritable_output(capsys, tmp_path, name, argv, is_file):
    out = Path("/proc") / f"quadgen-test-{os.getpid()}" / ("g.toml" if is_file else "out")
    _fails_cleanly(capsys, _fill(argv, OUT=out), tmp_path, needle="cannot write")
    assert not out.parent.exists()


@pytest.fixture
def full_disk(monkeypatch, tmp_path):
    """ENOSPC for every os.write into a file under tmp_path (the atomic writer and the output probe)."""
    real = os.write
    root = str(tmp_path)

    def write(fd, data):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            target = ""
        if target.startswith(root):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)
    return tmp_path


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc (Linux)")
@pytest.mark.parametrize(("name", "argv", "is_file"), OUTPUTS, ids=_IDS)
def test_full_disk(capsys, full_disk, name, argv, is_file):
    out = full_disk / "result"
    if is_file:
        out = out / "g.toml"
        out.parent.mkdir()
        out.write_text("# the previous static optimum\n[gains]\nkP1_att = 4.4\n")
    else:
        out.mkdir()
        (out / "previous.txt").write_text("previous results\n")
    _fails_cleanly(capsys, _fill(argv, OUT=out), full_disk, needle="No space left on device")


# ------------------------------------------------------------------------------ other user errors


def _csv(tmp_path: Path, rows: str, name: str = "traj.csv") -> Path:
    path = tmp_path / name
    path.write_text("t,x,y,z,yaw\n" + rows)
    return path


@pytest.mark.parametrize("command", ["simulate", "evaluate"])
def test_trajectory_shorter_than_one_agent_step(capsys, tmp_path, command):
    path = _csv(tmp_path, "0,0,0,0,0\n0.01,0,0,-0.1,0\n")
    line = _fails_cleanly(capsys, [command, "--trajectory", str(path), "--out", str(tmp_path / "o")], tmp_path)
    assert "shorter than one agent step" in line


@pytest.mark.parametrize("command", ["simulate", "evaluate"])
def test_trajectory_below_the_ground_is_refused(capsys, tmp_path, command):
    """z = +2 in NED is 2 m under the ground: it used to fly with RMSE 0 and reward +4000."""
    path = _csv(tmp_path, "0,0,0,0,0\n5,0,0,2,0\n10,0,0,2,0\n")
    line = _fails_cleanly(capsys, [command, "--trajectory", str(path)], tmp_path)
    assert "traj.csv:3:" in line and "below the ground" in line


@pytest.mark.parametrize(("argv", "option"), [
    (["optimize-gains", "--seed", "-1"], "--seed"),
    (["simulate", "--seed", "-1"], "--seed"),
    (["evaluate", "--seed", "-1"], "--seed"),
    (["train", "--seed", "-1"], "--seed"),
    (["sitl", "--seed", "-1"], "--seed"),
    (["evaluate", "--seeds", "0"], "--seeds"),
    (["optimize-gains", "--popsize", "0"], "--popsize"),
    (["train", "--episodes", "0"], "--episodes"),
    (["train", "--max-wall-s", "-5"], "--max-wall-s"),
])
def test_bad_numbers_are_refused_by_name(capsys, argv, option):
    rc, _, err = run_cli(capsys, argv)
    assert rc == 2 and option in err and "Traceback" not in err, err


def test_actor_with_another_observation_count_is_refused(capsys, tmp_path):
    """An actor trained for 10 observations: one line naming both counts (was a RuntimeError)."""
    from quadgen.rl.checkpoint import save_checkpoint, save_policy
    from quadgen.rl.config import load_train_config
    from quadgen.rl.networks import Actor

    actor = Actor(np.zeros(10), np.ones(10))
    full = save_checkpoint(tmp_path / "full.pt", {"agent": {"actor": actor.state_dict()},
                                                  "config": load_train_config().to_dict(), "act_dim": 5})
    policy = save_policy(full, tmp_path / "ten.pt")
    line = _fails_cleanly(capsys, ["evaluate", str(policy), "--out", str(tmp_path / "o")], tmp_path)
    assert "10 observations" in line and "12" in line
    rc, _, err = run_cli(capsys, ["sitl", str(policy)])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "ten.pt" in err


def test_cuda_device_in_a_config_without_cuda(capsys, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    cfg = tmp_path / "gpu.toml"
    cfg.write_text('device = "cuda"\n')
    line = _fails_cleanly(capsys, ["train", "--config", str(cfg), "--out", str(tmp_path / "run")], tmp_path)
    assert "'device' = 'cuda'" in line and "no CUDA device" in line
    assert not (tmp_path / "run").exists()  # no empty run folder


def test_training_period_must_match_the_environment(capsys, tmp_path):
    cfg = tmp_path / "slow.toml"
    cfg.write_text("Ts = 0.1\n")
    line = _fails_cleanly(capsys, ["train", "--config", str(cfg), "--out", str(tmp_path / "run")], tmp_path)
    assert "'Ts' = 0.1 s" in line and "0.05 s" in line


def test_top_level_errors_are_one_line(capsys, tmp_path, monkeypatch):
    """An OSError the command did not foresee, and Ctrl-C, end in one line (exit 2 and 130), no traceback."""
    import quadgen.cli as cli

    def broken(argv):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(tmp_path / "x"))

    def interrupted(argv):
        raise KeyboardInterrupt

    monkeypatch.setitem(cli.COMMANDS, "selfcheck", (broken, "test"))
    rc, _, err = run_cli(capsys, ["selfcheck"])
    assert rc == 2 and err.strip() == f"quadgen selfcheck: error: {tmp_path / 'x'}: Permission denied"
    monkeypatch.setitem(cli.COMMANDS, "selfcheck", (interrupted, "test"))
    rc, _, err = run_cli(capsys, ["selfcheck"])
    assert rc == 130 and err.strip() == "quadgen selfcheck: interrupted"


def test_linearize_plot_onto_a_file_is_refused_before_the_work(tmp_path, capsys):

    target = tmp_path / "afile"
    target.write_text("keep")
    assert main(["linearize", "--plot", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a folder" in err and "Traceback" not in err
    assert target.read_text() == "keep"
