"""Training run folders: one run per folder, numbered by default, locked while a run writes to it.

- ``quadgen train`` without ``--out`` starts each run in a new folder ``runs/train-001``,
  ``runs/train-002``, ... (the first free number), so two plain calls never touch each other's files.
- A fresh run into a folder that already holds a run (a ``last.pt``, ``best.pt``, numbered checkpoint,
  ``episodes.csv``, TensorBoard events or ``config.toml``) is refused: :class:`RunFolderError` says to
  ``--resume`` it, ``--force`` a new run over it, or pick another ``--out``.  ``--force`` deletes those
  files of the old run first (and nothing else in the folder).
- While a run writes to a folder it holds an exclusive lock on ``FOLDER/.lock`` (``flock``; the
  kernel releases it when the process ends, even by SIGKILL), so a second run into the same folder
  is refused instead of interleaving checkpoints.  Holding it, the run removes the temporary files a
  killed writer left behind.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
from collections.abc import Iterator
from pathlib import Path

from quadgen.io.atomic import remove_stale_temps
from quadgen.rl.config import ConfigError

__all__ = [
    "DEFAULT_PARENT",
    "LOCK_NAME",
    "RunFolderError",
    "clear_run",
    "latest_run_dir",
    "lock_run_folder",
    "next_run_dir",
    "remove_stale_run_temps",
    "run_files",
]

DEFAULT_PARENT = Path("runs")
STEM = "train"
LOCK_NAME = ".lock"
_NUMBERED = re.compile(rf"^{STEM}-(\d+)$")
# Files a run writes (checkpoints, logs, its configuration and the parameters it used).
_RUN_GLOBS = ("last.pt", "best.pt", "ckpt_*.pt", "episodes.csv", "events.out.tfevents.*", "config.toml",
              "run.json", "params.toml", "plant_params.toml")
# Temporary names of older quadgen versions (no owner pid): mkstemp names and ``.last.pt.<pid>.tmp``.
_LEGACY_TEMP = re.compile(r"^\.(ckpt_\d+\.pt|last\.pt|best\.pt|config\.toml|episodes\.csv)\.[A-Za-z0-9_]+\.tmp$")


class RunFolderError(ConfigError):
    """A run folder cannot be used as asked (holds another run, is locked, is not a folder)."""


def run_files(folder: str | Path) -> list[Path]:
    """The files of a training run in ``folder`` (empty if it holds none or does not exist)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted({p for pattern in _RUN_GLOBS for p in folder.glob(pattern) if p.is_file()})


def _numbered(parent: Path) -> list[tuple[int, Path]]:
    if not parent.is_dir():
        return []
    out = [(int(m.group(1)), p) for p in parent.iterdir() if (m := _NUMBERED.match(p.name))]
    return sorted(out)


def next_run_dir(parent: str | Path = DEFAULT_PARENT) -> Path:
    """``parent/train-NNN`` with the first number above every existing one (``train-001`` first)."""
    parent = Path(parent)
    numbers = [n for n, _ in _numbered(parent)]
    return parent / f"{STEM}-{(max(numbers) + 1) if numbers else 1:03d}"


def latest_run_dir(parent: str | Path = DEFAULT_PARENT) -> Path | None:
    """The highest-numbered ``parent/train-NNN`` holding a ``last.pt`` (for ``--resume`` without
    ``--out``), else a ``parent/train`` of older versions with one, else None."""
    parent = Path(parent)
    for _, path in reversed(_numbered(parent)):
        if (path / "last.pt").is_file():
            return path
    legacy = parent / STEM
    return legacy if (legacy / "last.pt").is_file() else None


def clear_run(folder: str | Path) -> list[Path]:
    """Delete the files of the run in ``folder`` (``--force``); other files stay.  Returns them."""
    removed = run_files(folder)
    for path in removed:
        path.unlink(missing_ok=True)
    return removed


def remove_stale_run_temps(folder: str | Path) -> list[Path]:
    """Temporary files of killed writers in a folder this process holds locked (any owner, old names too)."""
    return remove_stale_temps(folder, legacy=lambda name: _LEGACY_TEMP.match(name) is not None)


@contextlib.contextmanager
def lock_run_folder(folder: str | Path) -> Iterator[Path]:
    """Hold ``folder/.lock`` exclusively for the block; RunFolderError if another process holds it."""
    folder = Path(folder)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = ""
            with contextlib.suppress(OSError, ValueError):
                owner = f" (pid {int(os.pread(fd, 32, 0).decode().strip())})"
            raise RunFolderError(f"{folder}: another quadgen train is writing to this folder{owner}; "
                                 "wait for it to end or choose another --out") from None
        with contextlib.suppress(OSError):  # informational only; a full disk must not stop the run here
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock
