"""Write the rendered file map to disk (only what changed, atomically) or compare it with the disk."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write(files: dict[str, str], out_dir: Path) -> list[str]:
    """Write ``files`` under ``out_dir``; returns the paths whose content changed."""
    changed = []
    for rel, text in files.items():
        path = out_dir / rel
        data = text.encode()
        if path.exists() and path.read_bytes() == data:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        changed.append(rel)
    return changed


def differences(files: dict[str, str], out_dir: Path) -> list[str]:
    """Paths of ``files`` that are missing under ``out_dir`` or differ from it by any byte."""
    out = []
    for rel, text in files.items():
        path = out_dir / rel
        if not path.exists() or path.read_bytes() != text.encode():
            out.append(rel)
    return out
