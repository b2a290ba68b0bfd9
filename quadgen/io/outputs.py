"""Checks of a command's outputs *before* its long work: a flight, a training run, a search.

``check_output_dir(path)`` and ``check_output_file(path)`` refuse, with one :class:`OutputError`
line, an output that cannot be written: a folder that is a file, a file that is a folder, a parent
that is a file, a read-only or unwritable place, or a full disk (found by writing and syncing a
small probe file where the output will go).  They create nothing that stays: the probe is removed.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

from quadgen.io.atomic import OutputError, describe, temp_path

__all__ = ["check_output_dir", "check_output_file", "probe_writable"]

_PROBE = b"quadgen write probe\n" * 205  # 4 KiB: one page, so a full disk fails here, not later


def _existing_ancestor(path: Path) -> Path:
    """The nearest existing folder at or above ``path``; OutputError if a file is in the way."""
    p = path.absolute()
    while not p.exists():
        if p.is_symlink():  # a dangling link
            raise OutputError(path, f"{p} is a broken symbolic link", errno.ENOENT)
        p = p.parent
    if not p.is_dir():
        if p == path.absolute():
            raise OutputError(path, "it exists and is a file, not a folder", errno.ENOTDIR)
        raise OutputError(path, f"{p} is a file, not a folder", errno.ENOTDIR)
    return p


def probe_writable(folder: Path, target: Path) -> None:
    """Write, sync and remove a small file in the existing folder ``folder`` (OutputError naming ``target``)."""
    tmp = temp_path(folder / "probe")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        reason = describe(exc)
        if exc.errno in (errno.ENOENT, errno.EACCES, errno.EPERM, errno.EROFS):
            reason = f"{folder} does not accept new files ({reason})"
        raise OutputError(target, reason, exc.errno) from None
    try:
        view = memoryview(_PROBE)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    except OSError as exc:
        raise OutputError(target, describe(exc), exc.errno) from None
    finally:
        os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def check_output_dir(path: str | Path) -> Path:
    """``path`` is, or can be created as, a folder whose files can be written (nothing is created)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(path, "it exists and is a file, not a folder", errno.ENOTDIR)
    probe_writable(_existing_ancestor(path), path)
    return path


def check_output_file(path: str | Path) -> Path:
    """``path`` can be written as a file: not a folder, its parent a (creatable) writable folder."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(path, "it is a folder, not a file", errno.EISDIR)
    if path.name in ("", ".", ".."):
        raise OutputError(path, "not a file name", errno.EINVAL)
    probe_writable(_existing_ancestor(path.parent), path)
    return path
