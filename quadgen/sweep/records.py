"""The sweep folder on disk: the plan (``sweep.json``), one record per finished trial, atomic writes.

    DIR/sweep.json              the expanded plan: every trial's spec (a resumed sweep must match it)
    DIR/sweep.toml              the sweep file as it was run
    DIR/trials/<id>/record.json the trial's figures or its error, written when the trial ends
    DIR/summary.json, .csv      the table (quadgen.sweep.summary)

A trial with a record whose status is "ok" is finished and is never run again; one without a record
(interrupted) or with an error record runs again on ``--resume``.  Records are written by the driver
(the ``quadgen sweep`` process) from what the trial reported through Ray, so they exist even when the
trial ran on another machine.  Every file is written whole or not at all (temporary file, fsync,
rename).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from quadgen.sweep.spec import SweepError

PLAN = "sweep.json"
RECORD = "record.json"


def clean(value: Any) -> Any:
    """``value`` with NaN and infinities as None (JSON has neither), tuples as lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    return value


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (a temporary file beside it, fsync, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def write_json_atomic(path: str | Path, data: Any) -> Path:
    return write_text_atomic(path, json.dumps(clean(data), indent=2, allow_nan=False) + "\n")


def read_json(path: Path) -> Any | None:
    """The JSON at ``path``, or None when there is none (or it cannot be read)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def first_difference(a: Any, b: Any, where: str = "") -> str | None:
    """The first path at which two JSON values differ ("config.max_wall_s: 600 -> 300"), or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                return f"{where}{key}: {a.get(key, 'missing')!r} -> {b.get(key, 'missing')!r}"
            diff = first_difference(a[key], b[key], f"{where}{key}.")
            if diff:
                return diff
        return None
    if a != b:
        shown = [v if len(repr(v)) < 60 else f"{repr(v)[:57]}..." for v in (a, b)]
        return f"{where.rstrip('.')}: {shown[0]!r} -> {shown[1]!r}"
    return None


class SweepFolder:
    """``DIR`` of a sweep: where its plan, trials, records and summary live."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).expanduser().resolve()

    def trial_dir(self, trial_id: str) -> Path:
        return self.root / "trials" / trial_id

    def record(self, trial_id: str) -> dict[str, Any] | None:
        return read_json(self.trial_dir(trial_id) / RECORD)

    def save_record(self, trial_id: str, record: dict[str, Any]) -> Path:
        return write_json_atomic(self.trial_dir(trial_id) / RECORD, record)

    def records(self) -> dict[str, dict[str, Any]]:
        """Every record in DIR/trials, by trial id."""
        out = {}
        for path in sorted((self.root / "trials").glob(f"*/{RECORD}")):
            rec = read_json(path)
            if isinstance(rec, dict):
                out[path.parent.name] = rec
        return out

    def prepare(self, plan_record: dict[str, Any], sweep_text: str, resume: bool) -> None:
        """:meth:`check` the plan against ``DIR``, then :meth:`write_plan`."""
        self.check(plan_record, resume)
        self.write_plan(plan_record, sweep_text)

    def check(self, plan_record: dict[str, Any], resume: bool) -> None:
        """SweepError when ``DIR`` and the plan clash (writes nothing).

        Without ``resume``, ``DIR`` must be new or empty. With it, ``DIR`` must hold a sweep whose
        trials that keep their id also keep their spec (new trials may be added, e.g. more seeds).
        """
        plan_path = self.root / PLAN
        old = read_json(plan_path)
        if not resume:
            if plan_path.exists():
                raise SweepError(f"{self.root} already holds the sweep {old.get('name') if old else '?'!r}: "
                                 "add --resume to continue it, or choose another --out")
            if self.root.exists() and (not self.root.is_dir() or any(self.root.iterdir())):
                raise SweepError(f"--out {self.root} exists and is not an empty folder")
        else:
            if not isinstance(old, dict):
                raise SweepError(f"--resume: {self.root} holds no sweep ({PLAN} missing or unreadable)")
            _check_same(old, plan_record)

    def write_plan(self, plan_record: dict[str, Any], sweep_text: str) -> None:
        """Write ``DIR/sweep.json`` and ``DIR/sweep.toml`` (SweepError if the folder cannot be written)."""
        plan_path = self.root / PLAN
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            write_json_atomic(plan_path, plan_record)
            write_text_atomic(self.root / "sweep.toml", sweep_text)
        except OSError as exc:
            raise SweepError(f"cannot write the sweep folder {self.root}: {exc.strerror or exc}") from None


#: Where an input came from (a path): provenance, not part of what a trial computes.
_PROVENANCE = frozenset({"config_file", "file", "static_source"})


def _content(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _content(v) for k, v in value.items() if k not in _PROVENANCE}
    return value


def _check_same(old: dict[str, Any], new: dict[str, Any]) -> None:
    """A resumed plan must compute what the stored one does (moved files are fine, changed ones are not)."""
    old, new = _content(old), _content(new)
    if ("search" in old) != ("search" in new):
        raise SweepError("--resume: the sweep folder holds a " + ("search" if "search" in old else "grid") +
                         "; this sweep file is not one")
    if "search" in new:
        a = {k: v for k, v in old["search"].items() if k != "samples"}
        b = {k: v for k, v in new["search"].items() if k != "samples"}
        diff = first_difference(a, b)
        if diff:
            raise SweepError(f"--resume: the search differs from the one in the folder ({diff}); "
                             "use a new --out")
        return
    for trial_id, spec in new["trials"].items():
        if trial_id in old.get("trials", {}):
            diff = first_difference(old["trials"][trial_id], spec)
            if diff:
                raise SweepError(f"--resume: trial {trial_id} was planned with other settings ({diff}); "
                                 "use a new --out")
