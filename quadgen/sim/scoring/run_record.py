"""What made a result folder: ``run.json`` (the command line, the inputs, quadgen's version), written last,
and the files of an earlier run that the new one does not rewrite, removed.

``simulate --out DIR`` writes into a folder that may hold an earlier run (the default job of ``make run``
writes ``out/simulate`` every time).  :func:`start_run` removes the earlier ``run.json`` first, each file is
then written atomically (:mod:`quadgen.io.atomic`), :func:`finish_run` removes the earlier run's files of the
command's own names that this run did not write (an old ``timeseries_controller.csv`` beside a new flight
without ``--controller-log``) and writes ``run.json`` last, listing the files.  So a folder with a
``run.json`` holds exactly the files of that run, all complete; a folder without one holds an interrupted
run.  Files of other names are never touched.
"""

from __future__ import annotations

import contextlib
import shlex
import sys
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from quadgen.io import jsonout
from quadgen.io.atomic import write_text
from quadgen.model.params import CONTROLLERS, Params, ParamsError, load_controller

__all__ = ["RUN_JSON", "command_line", "controller_name", "finish_run", "quadgen_version", "start_run"]

#: The record of a result folder.
RUN_JSON = "run.json"


def quadgen_version() -> str:
    """The installed quadgen's version ("unknown" in a source tree that was never installed)."""
    try:
        return version("quadgen")
    except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
        return "unknown"


def command_line(command: str, argv: Sequence[str]) -> str:
    """``quadgen COMMAND ARGS...`` as a shell would take it back."""
    return shlex.join(["quadgen", command, *argv])


def controller_name(params: Params) -> str:
    """The named controller ``params`` are (quadgen.model.params.CONTROLLERS), else their parameter file."""
    for name in CONTROLLERS:
        with contextlib.suppress(ParamsError, OSError):
            if params == load_controller(name):
                return name
    return str(params.source)


def start_run(out: Path) -> None:
    """Before the first file of a new run: the earlier run's record goes (it no longer describes the folder)."""
    with contextlib.suppress(FileNotFoundError):
        (out / RUN_JSON).unlink()


def finish_run(out: Path, names: Sequence[str], written: Sequence[Path], record: dict[str, Any]) -> Path:
    """After the last file: remove the files called one of ``names`` that this run did not write (an earlier
    run's, each said on stderr), then write ``run.json`` (``record`` with the files' names)."""
    kept = {Path(p).name for p in written}
    for name in names:
        path = out / name
        if name != RUN_JSON and name not in kept and path.is_file():
            path.unlink()
            print(f"note: removed {path}, an earlier run's (this run does not write it)", file=sys.stderr)
    files = [Path(p).name for p in written]
    return write_text(out / RUN_JSON, jsonout.dumps({**record, "files": files}, indent=2) + "\n")
