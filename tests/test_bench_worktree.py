"""bench/_worktree.py: benchmarks against "the loop of before" run that commit's own code, from a
temporary git worktree that is removed afterwards."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import _worktree  # noqa: E402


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
