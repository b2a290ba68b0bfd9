"""One atomic file writer: a unique temporary file beside the target, fsync, then ``os.replace``.

A reader (or a crash, a full disk, a Ctrl-C) never sees a half-written file: the target is either
the old file or the complete new one.  On any failure the temporary file is removed and the
previous target is left as it was.  Failures of the operating system become :class:`OutputError`,
which names the file and the system's own reason (``No space left on device``, ``Permission
denied``), never a symptom of it.

Temporary names are ``.<name>.<pid>.<8 hex>.tmp<suffix>``: unique per process and call, hidden,
with the target's extension last (matplotlib picks the format from it).  A process killed while it
writes (SIGKILL, power loss) leaves such a file behind; :func:`remove_stale_temps` removes the ones
whose process is gone.

All bytes pass through ``os.write`` (a small raw file object under Python's buffered writer), so a
test can inject a full disk by patching ``os.write``.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import re
import secrets
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

__all__ = [
    "OutputError",
    "atomic_open",
    "copy_file",
    "is_temp_name",
    "remove_stale_temps",
    "replace_by_link",
    "temp_path",
    "write_bytes",
    "write_text",
]

_TEMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.(?P<token>[0-9a-f]{8})\.tmp(?:\.[^.]*)?$")


class OutputError(OSError):
    """A file or folder cannot be written; ``str()`` names it and the operating system's reason."""

    def __init__(self, path: str | Path, reason: str, err: int | None = None) -> None:
        super().__init__(err or 0, reason, str(path))
        self.path, self.reason = Path(path), reason

    def __str__(self) -> str:
        return f"cannot write {self.path}: {self.reason}"


def describe(exc: BaseException) -> str:
    """The operating system's reason of an OSError (``No space left on device``), else ``str(exc)``."""
    if isinstance(exc, OutputError):
        return exc.reason
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return str(exc) or type(exc).__name__


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temp_path(path: str | Path) -> Path:
    """A fresh temporary name beside ``path`` (not created)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp{path.suffix}")


def is_temp_name(name: str) -> bool:
    """True for a name made by :func:`temp_path`."""
    return _TEMP.match(name) is not None


def _create_temp(path: Path) -> tuple[int, Path]:
    for _ in range(100):
        tmp = temp_path(path)
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666 & ~_umask() | 0o600), tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(path, describe(exc), exc.errno) from exc
    raise OutputError(path, "could not create a temporary file beside it", errno.EEXIST)


class _RawFd(io.RawIOBase):
    """An unbuffered file on a descriptor; every write goes through ``os.write`` (and is remembered)."""

    def __init__(self, fd: int) -> None:
        super().__init__()
        self.fd = fd
        self.error: OSError | None = None

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        return os.lseek(self.fd, offset, whence)

    def tell(self) -> int:
        return os.lseek(self.fd, 0, os.SEEK_CUR)

    def fileno(self) -> int:
        return self.fd

    def write(self, b: Any) -> int:
        try:
            return os.write(self.fd, b)
        except OSError as exc:
            self.error = self.error or exc
            raise

    def close(self) -> None:
        if not self.closed:
            try:
                os.close(self.fd)
            finally:
                super().close()


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # not possible on every platform; the data itself is already fsynced
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", encoding: str = "utf-8",
                newline: str | None = None) -> Iterator[IO[Any]]:
    """``with atomic_open(path, "w"|"wb") as f: ...``: ``path`` appears complete when the block ends.

    An exception in the block (or in flushing, syncing, renaming) removes the temporary file and
    leaves ``path`` as it was; an OSError is raised as :class:`OutputError` with the real reason.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes new files: mode 'w' or 'wb', got {mode!r}")
    path = Path(path)
    fd, tmp = _create_temp(path)
    raw = _RawFd(fd)
    buffered = io.BufferedWriter(raw, buffer_size=1 << 20)
    f: IO[Any] = buffered if mode == "wb" else io.TextIOWrapper(buffered, encoding=encoding, newline=newline)
    try:
        yield f
        f.flush()
        os.fsync(fd)
        f.close()
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(Exception):
            f.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        cause = raw.error or (exc if isinstance(exc, OSError) else None)
        if cause is not None and not isinstance(exc, OutputError):
            raise OutputError(path, describe(cause), cause.errno) from exc
        raise
    _fsync_dir(path.parent)


def write_text(path: str | Path, text: str, newline: str | None = None) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w", newline=newline) as f:
        f.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_with(path: str | Path, writer: Callable[[IO[bytes]], Any]) -> Path:
    """``writer(binary_file)`` fills ``path`` atomically (``torch.save``, ``fig.savefig``, ...)."""
    with atomic_open(path, "wb") as f:
        writer(f)
    return Path(path)


def copy_file(src: str | Path, dst: str | Path) -> Path:
    """Copy ``src`` over ``dst`` atomically."""
    with open(src, "rb") as s, atomic_open(dst, "wb") as d:
        while chunk := s.read(1 << 24):
            d.write(chunk)
    return Path(dst)


def replace_by_link(src: str | Path, dst: str | Path) -> Path:
    """Make ``dst`` the complete file ``src``: a hard link (else a copy) under a temporary name, then
    an atomic rename over ``dst``."""
    src, dst = Path(src), Path(dst)
    tmp = temp_path(dst)
    try:
        os.link(src, tmp)
    except OSError:
        return copy_file(src, dst)
    try:
        os.replace(tmp, dst)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise OutputError(dst, describe(exc), exc.errno) from exc
    _fsync_dir(dst.parent)
    return dst


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    except OSError:
        return True
    return True


def remove_stale_temps(folder: str | Path, legacy: Callable[[str], bool] | None = None) -> list[Path]:
    """Remove temporary files of :func:`temp_path` in ``folder`` whose writing process is gone.

    ``legacy(name)``: also remove names that predate the pid-stamped ones (only call it with a folder
    you hold locked, since those names carry no owner).  Returns what was removed.
    """
    removed: list[Path] = []
    folder = Path(folder)
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP.match(entry.name)
        stale = (m is not None and not _alive(int(m.group("pid")))) or (
            m is None and legacy is not None and legacy(entry.name))
        if stale and entry.is_file(follow_symlinks=False):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed
