"""bench/_worktree.py: benchmarks against "the loop of before" run that commit's own code, from a
temporary git worktree that is removed afterwards."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.bench_loader import bench_module

ROOT = Path(__file__).resolve().parents[1]
_worktree = bench_module("_worktree")


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=True).stdout


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="not a git checkout")
def test_checkout_runs_that_commits_code_and_leaves_nothing() -> None:
    head = _worktree.resolve("HEAD")
    assert len(head) == 40 and head == _git("rev-parse", "HEAD").strip()
    with _worktree.checkout("HEAD") as tree:
        assert tree.is_dir() and str(tree) in _git("worktree", "list")
        assert (tree / "quadgen" / "__init__.py").read_bytes() == _git("show", "HEAD:quadgen/__init__.py").encode()
        out = _worktree.run_python(tree, "import json, quadgen; print(json.dumps({'file': quadgen.__file__}))")
        assert Path(out["file"]).resolve().is_relative_to(tree.resolve())  # the worktree's package, not this one
        with pytest.raises(RuntimeError, match="exit 3"):
            _worktree.run_python(tree, "raise SystemExit(3)")
    assert not tree.exists() and str(tree) not in _git("worktree", "list")


def test_an_unknown_commit_is_one_clear_error() -> None:
    with pytest.raises(ValueError, match="no commit"):
        _worktree.resolve("no-such-commit-0123")


def test_train_speed_runs_the_train_command_with_the_variant_and_budget(tmp_path: Path) -> None:
    """bench/train_speed.py's side-by-side unit: `quadgen train --json` in a fresh process, the variant's
    keys over the config, no reward stop, the wall budget as the stop."""
    train_speed = bench_module("train_speed")
    cfg = tmp_path / "small.toml"
    # a table last: the variant's keys and the budget must not land inside it
    cfg.write_text("num_envs = 2\nbatch_size = 1024\nlearning_starts = 64\nreward_margin = 5.0\n"
                   "[randomize]\nmass = [-0.1, 0.1]\n")
    row = train_speed.train_run(str(cfg), {"batch_size": 64, "learner": "autograd"}, 3.0)
    assert row["stop_reason"] == "max_wall_s" and row["updates"] > 0 and row["wall_s"] >= 3.0
    assert row["updates_per_s"] == row["updates"] / row["wall_s"]
    with pytest.raises(RuntimeError, match="quadgen train failed"):
        train_speed.train_run(str(cfg), {"batch_size": 0}, 3.0)
