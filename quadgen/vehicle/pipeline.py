"""A resumable pipeline of stages in one folder (``quadgen vehicle``; docs/vehicle.md).

Each stage writes its outputs into the folder and returns their names; the folder's
``pipeline.json`` (rewritten atomically after every stage) records, per stage, its outputs, its
wall time and when it finished.  A stage counts as done when it is recorded and every output it
named is still there: a later run skips it, an interrupted stage (never recorded) runs again, and a
stage whose inputs were redone runs again because every stage after a redone one is redone.
Progress is one line per stage with the time it took.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps

STATE = "pipeline.json"


@dataclass(frozen=True)
class Stage:
    """A named step: ``run(folder)`` does the work and returns the names of the files it wrote."""

    name: str
    what: str
    run: Callable[[Path], list[str]]


def load_state(folder: Path) -> dict[str, Any]:
    try:
        state = json.loads((folder / STATE).read_text())
    except (OSError, json.JSONDecodeError):
        return {"stages": {}}
    return state if isinstance(state.get("stages"), dict) else {"stages": {}}


def done(state: dict[str, Any], folder: Path, name: str) -> bool:
    rec = state["stages"].get(name)
    return bool(rec) and all((folder / f).is_file() for f in rec.get("outputs", []))


def run_pipeline(folder: Path, stages: list[Stage], say: Callable[[str], None] = print,
                 deploy: dict[str, str] | None = None) -> dict[str, Any]:
    """Run the stages not done yet, in order; the state written after each one.  ``deploy``: what the
    folder's result is (e.g. the parameter files to fly), recorded in the state at the end."""
    folder.mkdir(parents=True, exist_ok=True)
    state = load_state(folder)
    redo = False
    for k, stage in enumerate(stages, 1):
        head = f"[{k}/{len(stages)}] {stage.name}: {stage.what}"
        if not redo and done(state, folder, stage.name):
            say(f"{head}: done before ({state['stages'][stage.name]['wall_s']} s), kept")
            continue
        redo = True                      # everything after a redone stage is redone
        say(f"{head} ...")
        t0 = time.monotonic()
        outputs = stage.run(folder)
        wall = round(time.monotonic() - t0, 1)
        state["stages"][stage.name] = {"outputs": outputs, "wall_s": wall,
                                       "finished": datetime.now(UTC).isoformat(timespec="seconds")}
        write_text(folder / STATE, dumps(state, indent=2) + "\n")
        say(f"{head}: done in {wall} s ({', '.join(outputs)})")
    state["total_wall_s"] = round(sum(s["wall_s"] for s in state["stages"].values()), 1)
    if deploy is not None:
        state["deploy"] = dict(deploy)
    write_text(folder / STATE, dumps(state, indent=2) + "\n")
    return state
