"""An optional exclusive lock around each PX4 build and flight (several users of one tree)."""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Callable, Iterator
from pathlib import Path


@contextlib.contextmanager
def exclusive(path: Path | None, say: Callable[[str], None] = print) -> Iterator[None]:
    """Hold ``flock(path, LOCK_EX)`` for the block (wait for it); no-op when ``path`` is None.

    The same lock as ``flock PATH command`` in a shell, so harness runs and hand-made builds queue.
    """
    if path is None:
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            say(f"waiting for the lock {path}")
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)        # closing the descriptor releases the lock
