"""The robustness run's record while it runs: rewritten (atomically) after every group, marked partial
until the last one, and read back by ``quadgen robustness --resume``.

A group (one condition and trajectory) flies every mismatch and seed of its cells in one batch, so its
cells finish together; the record gains them as the group ends.  A Ctrl-C, a crash or a kill leaves
the last record, complete JSON that says ``"partial": true``; a new run replaces the previous run's
record before its first flight, so the folder never shows an older run as this one.

Keys this module adds to the JSON of :func:`quadgen.robustness.report.report` (additive):

- ``partial``: true until every cell is in; ``cells_done``, ``cells_total``;
- ``run``: what the cells depend on, which a resumed run must share (:func:`run_config`): the
  candidate (name, kind, SHA-256 of its file) and its guard, the static set (name, gains), the
  parameters (SHA-256 of their values), the conditions and trajectories as given (with the SHA-256 of
  each file), the mismatches, the seeds, the backend;
- ``groups``: each finished group's :class:`~quadgen.robustness.runner.GroupResult`, every field
  (the per-seed RMSE of each gain setting, mismatch x seed; the wall times), so that the cells
  of a resumed run are computed from the same numbers as those of one that ran through.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.io import jsonout
from quadgen.io.atomic import write_text
from quadgen.io.inputs import InputError
from quadgen.model.params import Params
from quadgen.robustness.matrix import Matrix
from quadgen.robustness.report import report
from quadgen.robustness.runner import Candidate, GroupResult

__all__ = ["RECORD", "group_from_dict", "group_to_dict", "load_resumable", "record", "run_config", "write_record"]

#: The record's file name in the output folder.
RECORD = "robustness.json"


def _sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _given(spec: str) -> dict[str, Any]:
    """A condition or trajectory as given: its name, and the SHA-256 of its file when it is one."""
    return {"name": spec, "sha256": _sha256(spec) if Path(spec).is_file() else None}


def run_config(matrix: Matrix, candidate: Candidate, static_path: str | Path, static: np.ndarray, params: Params,
               backend: str = "c") -> dict[str, Any]:
    """What the cells of a run depend on (see the module docstring), as plain JSON values."""
    values = {k: v for k, v in dataclasses.asdict(params).items() if k != "source"}
    config = {
        "candidate": {"name": candidate.name, "kind": candidate.kind, "sha256": _sha256(candidate.path)},
        "guard": candidate.guard is not None,
        "static": {"name": Path(static_path).name, "gains": [float(g) for g in static]},
        "params": hashlib.sha256(jsonout.dumps(values, sort_keys=True).encode()).hexdigest(),
        "conditions": [_given(c) for c in matrix.conditions],
        "trajectories": [_given(t) for t in matrix.trajectories],
        "mismatches": {k: list(v) for k, v in matrix.mismatches.items()},
        "seeds": [int(s) for s in matrix.seeds],
        "backend": backend,
    }
    return json.loads(jsonout.dumps(config))


def group_to_dict(group: GroupResult) -> dict[str, Any]:
    """Every field of ``group`` as JSON values (arrays as nested lists, a non-finite RMSE as null)."""
    return jsonout.strict({f.name: getattr(group, f.name) for f in dataclasses.fields(group)})


def _restore(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _restore(v) for k, v in value.items()}
    if isinstance(value, list):
        a = np.array(value, dtype=object)
        missing = np.equal(a, None)
        if missing.any():  # a null of the JSON: a non-finite number
            a[missing] = np.nan
            return a.astype(float)
        return np.array(value)
    return value


def group_from_dict(data: Mapping[str, Any]) -> GroupResult:
    """The :class:`GroupResult` :func:`group_to_dict` wrote (KeyError when a field is missing)."""
    return GroupResult(**{f.name: _restore(data[f.name]) for f in dataclasses.fields(GroupResult)})


def record(groups: Sequence[GroupResult], matrix: Matrix, candidate: Candidate, static_name: str, wall_s: float,
           condition_names: Mapping[str, str], config: Mapping[str, Any]) -> dict[str, Any]:
    """The run's JSON with the finished ``groups`` (matrix order): the report of their cells and the keys
    of the module docstring."""
    rec = report(groups, matrix, candidate, static_name, wall_s, condition_names)
    done = len(rec["cells"])
    return {**rec, "partial": done < matrix.cells, "cells_done": done, "cells_total": matrix.cells,
            "run": dict(config), "groups": [group_to_dict(g) for g in groups]}


def write_record(path: str | Path, rec: Mapping[str, Any]) -> Path:
    """Write the record atomically (a reader, or a Ctrl-C, sees the previous one or this one)."""
    return write_text(path, jsonout.dumps(rec, indent=2) + "\n")


def load_resumable(path: str | Path, config: Mapping[str, Any]) -> tuple[dict[tuple[str, str], GroupResult], float]:
    """The finished groups of the record at ``path``, by (condition, trajectory) as given, and the wall time
    it took; InputError (one line) when there is no record, it is not one this module wrote, or its run
    was configured otherwise than ``config``."""
    path = Path(path)
    try:
        old = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"--resume: {path}: no such file (nothing to resume)") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"--resume: {path} is not a robustness record ({exc})") from None
    if not isinstance(old, dict) or not isinstance(old.get("run"), dict) or not isinstance(old.get("groups"), list):
        raise InputError(f"--resume: {path} is not a resumable robustness record (no 'run' and 'groups': "
                         "written by another tool or an older quadgen)")
    differ = [k for k in sorted(set(old["run"]) | set(config)) if old["run"].get(k) != config.get(k)]
    if differ:
        raise InputError(f"--resume: {path} holds a run with other {', '.join(differ)} than this one: give the "
                         "options it ran with, or leave out --resume to start again")
    try:
        groups = [group_from_dict(g) for g in old["groups"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"--resume: {path}: a finished group cannot be read back ({type(exc).__name__}: {exc})") \
            from None
    wall = old.get("wall_s")
    return {(g.condition, g.trajectory): g for g in groups}, float(wall) if isinstance(wall, (int, float)) else 0.0
