"""All-or-nothing writes of several files: what they held before is kept and put back if any write fails.

``with Rollback(paths):`` reads the bytes of each path (or notes that it does not exist) and the folders
that would have to be created; when the block raises (an error, a full disk, Ctrl-C), every path is
restored through :mod:`quadgen.io.atomic` (a file that did not exist is removed again, with the empty
folders made for it) and the exception goes on.  Used where one command replaces a set of files that
only mean something together (``quadgen export --ship``: the shipped agent, its envelope, its weights
and ``generated/``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType

from quadgen.io.atomic import write_bytes

__all__ = ["Rollback"]


class Rollback:
    """Restore ``paths`` to their present bytes if the ``with`` block raises (module docstring)."""

    def __init__(self, paths: Iterable[str | Path]) -> None:
        self._before: dict[Path, bytes | None] = {}
        self._folders: list[Path] = []
        for path in map(Path, paths):
            if path in self._before:
                continue
            self._before[path] = path.read_bytes() if path.is_file() else None
            folder = path.parent
            while not folder.exists() and folder not in self._folders:
                self._folders.append(folder)
                folder = folder.parent

    def __enter__(self) -> Rollback:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if kind is None:
            return
        for path, data in self._before.items():
            with contextlib.suppress(OSError):  # put back what can be; the original error is what counts
                if data is None:
                    path.unlink(missing_ok=True)
                elif not path.is_file() or path.read_bytes() != data:
                    write_bytes(path, data)
        for folder in sorted(self._folders, key=lambda p: len(p.parts), reverse=True):
            with contextlib.suppress(OSError):
                folder.rmdir()
