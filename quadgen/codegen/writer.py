"""Write a rendered file map to disk (only what changed, each file atomically) or compare it with the disk:
the files that differ, and the files under the folder that the map does not hold (``--check``)."""

from __future__ import annotations

from pathlib import Path

from quadgen.io.atomic import write_bytes


def write(files: dict[str, str], out_dir: Path) -> list[str]:
    """Write ``files`` under ``out_dir`` (through :mod:`quadgen.io.atomic`: a reader sees the old or
    the complete new file, never a part); returns the paths whose content changed."""
    changed = []
    for rel, text in files.items():
        path = Path(out_dir) / rel
        data = text.encode()
        if path.is_file() and path.read_bytes() == data:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes(path, data)
        changed.append(rel)
    return changed


def differences(files: dict[str, str], out_dir: Path) -> list[str]:
    """Paths of ``files`` that are missing under ``out_dir`` or differ from it by any byte."""
    out = []
    for rel, text in files.items():
        path = Path(out_dir) / rel
        if not path.is_file() or path.read_bytes() != text.encode():
            out.append(rel)
    return out


#: What a generated tree may hold besides the rendered files: Python's bytecode caches (the numpy
#: simulator is imported from generated/python; an installed wheel compiles it).
IGNORED_DIRS: frozenset[str] = frozenset({"__pycache__"})
IGNORED_SUFFIXES: tuple[str, ...] = (".pyc",)


def extra_files(files: dict[str, str], out_dir: Path) -> list[str]:
    """Paths (relative, posix, sorted) of the files under ``out_dir`` that ``files`` does not hold,
    bytecode caches aside (:data:`IGNORED_DIRS`, :data:`IGNORED_SUFFIXES`)."""
    root = Path(out_dir)
    if not root.is_dir():
        return []
    out = []
    for path in root.rglob("*"):
        rel = path.relative_to(root)
        if any(part in IGNORED_DIRS for part in rel.parts) or path.suffix in IGNORED_SUFFIXES or path.is_dir():
            continue
        if rel.as_posix() not in files:
            out.append(rel.as_posix())
    return sorted(out)
