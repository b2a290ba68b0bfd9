"""The code of an earlier commit, checked out next to this one, for benchmarks against "the loop of before".

A speed-up claimed against an earlier state of the code is measured against that code itself, not
against a switch in today's code that imitates it: :func:`checkout` makes a temporary ``git worktree``
of the commit (removed afterwards), and :func:`run_python` runs a snippet with that tree first on
``sys.path`` (same interpreter and installed libraries, so only quadgen differs).  The results record
the commit, never the temporary folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def resolve(rev: str) -> str:
    """The full commit hash of ``rev``; ValueError if the repository has no such commit."""
    res = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                         capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise ValueError(f"no commit {rev!r} in this repository (a shallow clone may lack it: git fetch --unshallow)")
    return res.stdout.strip()


@contextlib.contextmanager
def checkout(rev: str) -> Iterator[Path]:
    """A temporary worktree of commit ``rev`` (detached), removed on exit."""
    commit = resolve(rev)
    tmp = Path(tempfile.mkdtemp(prefix="quadgen-baseline-"))
    tree = tmp / "tree"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "--quiet", str(tree), commit],
                   check=True, capture_output=True)
    try:
        yield tree
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
                       check=False, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
        subprocess.run(["git", "-C", str(REPO), "worktree", "prune"], check=False, capture_output=True)


def run_python(tree: Path, code: str, timeout_s: float = 3600.0) -> dict:
    """Run ``code`` (which prints one JSON object as its last line) with ``tree`` first on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    res = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True,
                         timeout=timeout_s, check=False)
    if res.returncode != 0:
        tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"the baseline code failed (exit {res.returncode}): {tail[0]}")
    return json.loads(res.stdout.strip().splitlines()[-1])
