"""Training runs lose no data: one run per folder, resumes that keep best.pt and the budget, a full
disk that stops training with the previous checkpoints intact, killed writers cleaned up, Ctrl-C saved.

The library tests use the toy environment of test_rl_train (a second each); the command-line tests
train the real agent for a second of wall time.
"""

from __future__ import annotations

import errno
import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadgen.cli import main
from quadgen.rl import CheckpointError, load_checkpoint, train
from quadgen.rl.checkpoint import BEST, LAST
from quadgen.rl.run_folder import RunFolderError, lock_run_folder
from quadgen.rl.train import BudgetSpent, CheckpointWriteError
from tests.test_rl_train import ToyTrackingVecEnv, read_rows, small_cfg

ROOT = Path(__file__).resolve().parents[1]


def _hashes(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _cli(capsys, argv) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    return rc, capsys.readouterr().err


# ------------------------------------------------------------------------------ the command line


def test_two_plain_trains_keep_the_first_run_and_resume_reads_the_folder(capsys, tmp_path, monkeypatch):
    """As on a fresh clone: `quadgen train` twice with default arguments (and a one-second budget)
    gives two run folders; the first is untouched by the second.  `--resume` without --config
    continues from OUT/config.toml, and a spent budget is refused with nothing written."""
    monkeypatch.chdir(tmp_path)
    assert _cli(capsys, ["train", "--max-wall-s", "1", "--no-progress"])[0] == 0
    first = tmp_path / "runs" / "train-001"
    assert {"last.pt", "best.pt", "episodes.csv", "config.toml", "params.toml", "run.json"} <= set(os.listdir(first))
    before = _hashes(first)
    assert _cli(capsys, ["train", "--max-wall-s", "1", "--no-progress"])[0] == 0
    second = tmp_path / "runs" / "train-002"
    assert (second / "last.pt").is_file() and _hashes(first) == before

    # the budget of train-002 (1 s) is spent: refused at once, nothing changes
    before2 = _hashes(second)
    rc, err = _cli(capsys, ["train", "--resume", "--out", str(second), "--no-progress"])
    assert rc == 2 and "nothing to resume" in err and "max_wall_s = 1 s" in err and _hashes(second) == before2

    # --resume without --out or --config: the newest run, its config.toml (here with a larger budget)
    wall = load_checkpoint(second / LAST)["loop"]["wall_s"]
    rc, err = _cli(capsys, ["train", "--resume", "--max-wall-s", "2", "--no-progress"])
    assert rc == 0 and f"resuming {Path('runs') / 'train-002'}" in err
    assert load_checkpoint(second / LAST)["loop"]["wall_s"] >= max(wall, 2.0)
    assert _hashes(first) == before


def test_an_existing_run_needs_resume_or_force(capsys, tmp_path):
    out = tmp_path / "run"
    train(ToyTrackingVecEnv, small_cfg(max_episodes=8, checkpoint_every=2), out, progress=False)
    before = _hashes(out)
    rc, err = _cli(capsys, ["train", "--out", str(out)])
    assert rc == 2 and "already holds a training run" in err and "--resume" in err and "--force" in err
    with pytest.raises(RunFolderError, match="already holds a training run"):
        train(ToyTrackingVecEnv, small_cfg(max_episodes=4, checkpoint_every=2), out, progress=False)
    assert _hashes(out) == before
    # --force: the old run's files go, the new run's stay (pruning no longer mixes two runs)
    train(ToyTrackingVecEnv, small_cfg(max_episodes=4, checkpoint_every=2, keep_checkpoints=1), out,
          progress=False, overwrite=True)
    assert sorted(p.name for p in out.glob("ckpt_*.pt")) == ["ckpt_000004.pt"]
    assert [int(r["episode"]) for r in read_rows(out)] == [1, 2, 3, 4]


def test_a_folder_in_use_is_refused(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    with lock_run_folder(out), pytest.raises(RunFolderError, match="another quadgen train is writing"):
        train(ToyTrackingVecEnv, small_cfg(), out, progress=False)


def test_ctrl_c_saves_a_checkpoint_and_exits_130(tmp_path):
    """The real command, interrupted by SIGINT while it trains: last.pt written, exit status 130."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "quadgen.cli", "train", "--no-progress", "--out", "run"],
                            cwd=tmp_path, stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("manual-gain baseline"):
                break
        deadline = time.monotonic() + 120
        while not (tmp_path / "run" / "episodes.csv").exists() and time.monotonic() < deadline:
            time.sleep(0.1)  # the log is opened just before the training loop starts
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=120)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, "".join(lines) + rest
    assert "interrupted by SIGINT" in rest and "--resume --out run" in rest
    data = load_checkpoint(tmp_path / "run" / LAST)
    assert data["loop"]["env_steps"] > 0
    assert not list((tmp_path / "run").glob(".*.tmp*"))


# ---------------------------------------------------------------------------------- the library


def test_resume_keeps_the_best_checkpoint(tmp_path):
    """last.pt carries the best score *after* its own evaluation, so a resumed run that scores 2.0
    cannot replace a best.pt that scored 3.0 (it did, comparing with the stale 1.0)."""
    scores = iter([1.0, 3.0, 2.0])
    evaluator = lambda actor: next(scores)  # noqa: E731
    cfg = small_cfg(max_episodes=4, checkpoint_every=2)
    train(ToyTrackingVecEnv, cfg, tmp_path, progress=False, evaluator=evaluator)
    assert load_checkpoint(tmp_path / LAST)["loop"]["best_score"] == 3.0
    assert load_checkpoint(tmp_path / LAST)["loop"]["best_scores"] == [3.0]
    res = train(ToyTrackingVecEnv, cfg.replace(max_episodes=6), tmp_path, resume=True, progress=False,
                evaluator=evaluator)
    assert res.best_score == 3.0
    assert (tmp_path / BEST).stat().st_ino == (tmp_path / "ckpt_000004.pt").stat().st_ino


def test_resume_of_a_spent_budget_is_refused(tmp_path):
    cfg = small_cfg(max_episodes=4, checkpoint_every=2)
    train(ToyTrackingVecEnv, cfg, tmp_path, progress=False)
    before = _hashes(tmp_path)
    with pytest.raises(BudgetSpent, match="4 episodes of max_episodes = 4"):
        train(ToyTrackingVecEnv, cfg, tmp_path, resume=True, progress=False)
    assert _hashes(tmp_path) == before  # not one more step, no checkpoint rewritten


def test_full_disk_stops_training_at_the_first_failed_checkpoint(tmp_path, monkeypatch):
    """ENOSPC from the third checkpoint on: training stops there with the system's reason, the two
    checkpoints before it are intact, no temporary file is left, and it does not train on."""
    real = os.write
    out = tmp_path / "run"

    def write(fd, data):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            target = ""
        if target.startswith(str(out)) and ".tmp" in target and (out / "ckpt_000004.pt").exists():
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    if not Path("/proc/self/fd").is_dir():
        pytest.skip("needs /proc (Linux)")
    monkeypatch.setattr(os, "write", write)
    with pytest.raises(CheckpointWriteError) as info:
        train(ToyTrackingVecEnv, small_cfg(max_episodes=12, checkpoint_every=2), out, progress=False)
    message = str(info.value)
    assert "ckpt_000006.pt: save failed: No space left on device" in message
    assert "training stopped after 6 episodes" in message and "(episode 4), is intact" in message
    assert isinstance(info.value, CheckpointError)
    monkeypatch.setattr(os, "write", real)
    assert load_checkpoint(out / LAST)["loop"]["episodes"] == 4
    assert sorted(p.name for p in out.glob("ckpt_*.pt")) == ["ckpt_000002.pt", "ckpt_000004.pt"]
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    assert max(int(r["episode"]) for r in read_rows(out)) == 6
    res = train(ToyTrackingVecEnv, small_cfg(max_episodes=8, checkpoint_every=2), out, resume=True, progress=False)
    assert res.episodes == 8 and [int(r["episode"]) for r in read_rows(out)] == list(range(1, 9))


def test_temp_files_of_a_killed_writer_are_removed_on_the_next_start(tmp_path):
    """SIGKILL in the middle of a checkpoint write leaves its temporary file; the next run in the
    folder (it holds the folder's lock) removes it, and the old-style names too."""
    train(ToyTrackingVecEnv, small_cfg(max_episodes=2), tmp_path, progress=False)
    code = ("import os, signal, sys\nfrom quadgen.io.atomic import atomic_open\n"
            "cm = atomic_open(sys.argv[1], 'wb')\nf = cm.__enter__()\nf.write(b'x' * 100000)\nf.flush()\n"
            "os.kill(os.getpid(), signal.SIGKILL)\n")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "ckpt_000004.pt")],
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True)
    assert proc.returncode == -signal.SIGKILL
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".ckpt_000004.pt.")]
    assert len(left) == 1 and left[0].stat().st_size == 100000
    legacy = [tmp_path / ".ckpt_000002.pt.k3_x9a2q.tmp", tmp_path / ".last.pt.4242.tmp"]
    for p in legacy:
        p.write_bytes(b"half")
    keep = tmp_path / ".notes.tmp"  # not a quadgen temporary name: stays
    keep.write_text("mine")
    train(ToyTrackingVecEnv, small_cfg(max_episodes=4), tmp_path, resume=True, progress=False)
    assert not left[0].exists() and not any(p.exists() for p in legacy) and keep.exists()


def test_legacy_episodes_csv_is_renamed_on_resume(tmp_path):
    train(ToyTrackingVecEnv, small_cfg(max_episodes=2), tmp_path, progress=False)
    path = tmp_path / "episodes.csv"
    path.write_text(path.read_text().replace("rmse_rad", "rmse", 1))  # a file of an older quadgen
    train(ToyTrackingVecEnv, small_cfg(max_episodes=4), tmp_path, resume=True, progress=False)
    rows = read_rows(tmp_path)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4] and all(r["rmse_rad"] for r in rows)


@pytest.mark.parametrize(("budget", "unit"), [({"max_episodes": 4}, "episodes"), ({"max_wall_s": 1.0}, " s ")])
def test_progress_bar_has_total_eta_and_units(tmp_path, capsys, budget, unit):
    cfg = small_cfg(**{"max_episodes": 0, "reward_margin": 1e9, **budget})
    train(ToyTrackingVecEnv, cfg, tmp_path, baseline_reward=-100.0, progress=True)
    err = capsys.readouterr().err
    assert unit in err and "left]" in err and "env-steps/s" in err and "updates/s" in err and "rad" in err
    if "max_episodes" in budget:
        assert "4/4 episodes" in err
    assert np.isfinite(load_checkpoint(tmp_path / LAST)["loop"]["wall_s"])
