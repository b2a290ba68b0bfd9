"""`quadgen export [CHECKPOINT] [--out generated/c]`: bake a trained actor into flight C.

Loads the actor of a quadgen.rl training checkpoint (`quadgen.rl.checkpoint.load_actor`), takes its
`Actor.export_arrays()` and writes `quadgen_actor.h` / `quadgen_actor.c` (quadgen.deploy.actor_export)
into the output folder, each file through a temporary name and an atomic rename, so a failed export
never leaves a half-written actor next to the controller.  Without CHECKPOINT the shipped default
agent `quadgen/data/default_agent.pt` is exported.  A missing or corrupt checkpoint is one clear
error line and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from quadgen.deploy import actor_export as ax

REPO_ROOT = Path(__file__).resolve().parents[2]
#: The shipped default agent (a quadgen.rl checkpoint).
DEFAULT_AGENT = Path(__file__).resolve().parents[1] / "data" / "default_agent.pt"
DEFAULT_OUT = Path("generated") / "c"


class ExportError(RuntimeError):
    """The actor cannot be loaded or written; the message says what and where."""


def describe_source(path: Path) -> str:
    """The checkpoint as it is named in generated files: relative to the repository when inside it
    (no machine-specific absolute path), else only its file name."""
    p = Path(path).resolve()
    try:
        return p.relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return p.name


def load_actor_arrays(checkpoint: Path | str | None = None) -> tuple[dict[str, np.ndarray], str]:
    """`Actor.export_arrays()` of a checkpoint (default: the shipped agent) and its source name."""
    from quadgen.rl.checkpoint import CheckpointError, load_actor

    path = Path(checkpoint) if checkpoint is not None else DEFAULT_AGENT
    if checkpoint is None and not path.is_file():
        raise ExportError(
            f"no default agent shipped at {describe_source(path)}: pass a checkpoint "
            "(e.g. runs/<name>/last.pt from `quadgen train`)")
    try:
        actor = load_actor(path)
    except CheckpointError as exc:
        raise ExportError(str(exc)) from None
    arrays = actor.export_arrays()
    try:
        arrays = ax.check_arrays(arrays)
    except (KeyError, ValueError) as exc:
        raise ExportError(f"checkpoint {path}: actor does not fit the deployed 12-128-128-5 network: {exc}") \
            from None
    return arrays, describe_source(path)


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def export_actor(arrays: Mapping[str, np.ndarray], out_dir: Path, source: str) -> dict[str, Path]:
    """Render the actor C for `arrays` and write it into `out_dir` atomically (both files rendered
    before either is written); returns {file name: path}."""
    files = ax.render_actor_c(arrays, source)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, text in files.items():
        path = out_dir / name
        if not path.exists() or path.read_text() != text:
            _write_atomic(path, text)
        paths[name] = path
    return paths


def export_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `quadgen export`; returns the exit status (2 for a bad checkpoint)."""
    p = argparse.ArgumentParser(prog="quadgen export", description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", nargs="?", type=Path, default=None,
                   help=f"quadgen.rl checkpoint (default: the shipped agent {describe_source(DEFAULT_AGENT)})")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: generated/c)")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        arrays, source = load_actor_arrays(args.checkpoint)
        paths = export_actor(arrays, args.out, source)
    except ExportError as exc:
        print(f"quadgen export: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"quadgen export: error: cannot write {args.out}: {exc}", file=sys.stderr)
        return 2
    print(f"quadgen export: actor from {source} ({ax.num_params(arrays)} parameters) -> "
          + ", ".join(str(p) for p in paths.values()))
    return 0


if __name__ == "__main__":
    sys.exit(export_main())
