"""Reading PX4 ULog files with pyulog: clear refusals, topics as arrays on one time base, requirements.

:func:`open_log` parses a ``.ulg`` file and checks it: a missing file, a file that is not a ULog
(wrong magic bytes), one cut inside its header or message definitions, and one without any data
are :class:`~quadgen.logs.errors.LogError`; a file cut in the middle of its data (a log whose writer
stopped, e.g. on a crash) or corrupt in it is read as far as pyulog can, and carries its
:class:`~quadgen.logs.integrity.Integrity` and a warning (the commands refuse it without ``--force``:
:func:`quadgen.logs.integrity.check`).  A gzip-compressed log
(``.ulg.gz``) is read as the log it holds.  Times are seconds since the
log's start (``ulog.start_timestamp``), the time base of ``--from``/``--to``.

:meth:`FlightLogFile.require` checks, in one go, that every topic and field a command needs is in
the log and raises one line naming all that is missing.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import struct
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.logs.errors import LogError
from quadgen.logs.integrity import HEADER_SIZE, Integrity, assess, walk_frames

__all__ = ["FlightLogFile", "MAV_TYPE_NAMES", "open_log", "scan_messages"]

#: The 7 magic bytes that start every ULog file ("ULog" 0x01 0x12 0x35), then a version byte.
ULOG_MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"

#: MAVLink MAV_TYPE values a log may name (the parameter MAV_TYPE; vehicle_status.vehicle_type differs).
MAV_TYPE_NAMES: dict[int, str] = {
    1: "fixed wing", 2: "quadrotor", 3: "coaxial", 4: "helicopter", 13: "hexarotor", 14: "octorotor",
    15: "tricopter", 19: "VTOL tailsitter duo", 20: "VTOL tailsitter quad", 21: "VTOL tiltrotor",
    22: "VTOL standard (quadplane)", 10: "ground rover", 12: "submarine",
}


def scan_messages(data: bytes) -> tuple[int, int]:
    """(bytes in whole messages, total bytes) of a ULog's message frames
    (:func:`quadgen.logs.integrity.walk_frames`): the first is less than the second when the file was cut."""
    walk = walk_frames(data)
    return walk.whole, walk.size


@dataclass
class FlightLogFile:
    """A parsed ULog: topics (by name and instance), parameters, and what was noticed on reading."""

    path: Path
    ulog: Any
    warnings: list[str] = field(default_factory=list)
    integrity: Integrity = field(default_factory=lambda: Integrity(size=0, whole=0))
    #: The latest timestamp (µs) once damaged samples were dropped; None: pyulog's ``last_timestamp``.
    last_us: int | None = None

    # ------------------------------------------------------------------ time and topics
    @property
    def t0_us(self) -> int:
        """The log's start timestamp (microseconds of PX4 boot time)."""
        return int(self.ulog.start_timestamp)

    @property
    def duration_s(self) -> float:
        """Seconds from the log's start to its last timestamp."""
        last = self.ulog.last_timestamp if self.last_us is None else self.last_us
        return max(0.0, (int(last) - self.t0_us) / 1e6)

    def topics(self) -> list[str]:
        """Names of the logged topics that hold data (instance 0 or any)."""
        return sorted({d.name for d in self.ulog.data_list})

    def has(self, topic: str, multi_id: int = 0) -> bool:
        """True when ``topic`` (instance ``multi_id``) holds at least one sample."""
        return self._dataset(topic, multi_id) is not None

    def _dataset(self, topic: str, multi_id: int = 0) -> Any:
        for d in self.ulog.data_list:
            if d.name == topic and d.multi_id == multi_id and len(d.data.get("timestamp", ())) > 0:
                return d
        return None

    def fields(self, topic: str, multi_id: int = 0) -> set[str]:
        """Field names of ``topic`` (empty when it is not logged)."""
        d = self._dataset(topic, multi_id)
        return set() if d is None else set(d.data)

    def data(self, topic: str, multi_id: int = 0) -> dict[str, np.ndarray]:
        """All fields of ``topic`` as arrays; LogError naming the file when it is not logged."""
        d = self._dataset(topic, multi_id)
        if d is None:
            raise LogError(f"{self.path}: topic {topic!r} is not in the log")
        return d.data

    def times(self, topic: str, key: str = "timestamp", multi_id: int = 0) -> np.ndarray:
        """``key`` (microseconds) of every sample of ``topic``, in seconds since the log's start.

        ``key`` may be ``timestamp_sample`` (when the measurement was taken); a sample whose
        ``timestamp_sample`` is 0 (not set) falls back to its ``timestamp``."""
        d = self.data(topic, multi_id)
        t = np.asarray(d["timestamp"], dtype=np.int64)
        if key != "timestamp" and key in d:
            ts = np.asarray(d[key], dtype=np.int64)
            t = np.where(ts > 0, ts, t)
        return (t - self.t0_us) / 1e6

    def columns(self, topic: str, names: Sequence[str], multi_id: int = 0) -> np.ndarray:
        """Fields ``names`` of ``topic`` stacked as float columns (n, len(names))."""
        d = self.data(topic, multi_id)
        return np.column_stack([np.asarray(d[n], dtype=float) for n in names])

    def missing(self, needs: Mapping[str, Sequence[str]]) -> list[str]:
        """``topic`` or ``topic.field`` for each need the log does not satisfy."""
        out: list[str] = []
        for topic, names in needs.items():
            have = self.fields(topic)
            if not have:
                out.append(topic)
                continue
            out += [f"{topic}.{n}" for n in names if n not in have]
        return out

    def require(self, needs: Mapping[str, Sequence[str]], what: str) -> None:
        """LogError naming every missing topic and field unless the log has all of ``needs``."""
        missing = self.missing(needs)
        if missing:
            raise LogError(f"{self.path}: {what} needs {', '.join(missing)}, which the log does not have"
                           f"{self.topic_set_note()}")

    def topic_set_note(self) -> str:
        """A hint when the log has PX4's older topic set (before v1.13's control allocation)."""
        if self.has("actuator_controls_0") and not self.has("actuator_motors"):
            return (" (an older PX4 topic set: actuator_controls_0 and actuator_outputs, "
                    "without actuator_motors or trajectory_setpoint)")
        return ""

    # ------------------------------------------------------------------ parameters and vehicle
    def params(self) -> dict[str, Any]:
        """Parameters at the end of the log: the initial values updated by every logged change."""
        out = dict(self.ulog.initial_parameters)
        for change in self.ulog.changed_parameters:
            out[change[1]] = change[2]
        return out

    def param_changes(self, name: str) -> list[tuple[float, Any]]:
        """(time in s since the log's start, value) of each logged change of parameter ``name``."""
        return [((int(c[0]) - self.t0_us) / 1e6, c[2]) for c in self.ulog.changed_parameters if c[1] == name]

    def mav_type(self) -> int | None:
        """The MAV_TYPE parameter (2 = quadrotor, 22 = standard VTOL, ...), or None if not logged."""
        value = self.ulog.initial_parameters.get("MAV_TYPE")
        return None if value is None else int(value)

    def vehicle_description(self) -> str:
        """E.g. "quadrotor (MAV_TYPE 2)" or "unknown vehicle type"."""
        mt = self.mav_type()
        if mt is None:
            return "unknown vehicle type (no MAV_TYPE parameter)"
        return f"{MAV_TYPE_NAMES.get(mt, 'vehicle')} (MAV_TYPE {mt})"

    def is_vtol(self) -> bool:
        """True for a VTOL: MAV_TYPE 19-22, or vehicle_status.is_vtol set."""
        mt = self.mav_type()
        if mt is not None and 19 <= mt <= 22:
            return True
        if self.has("vehicle_status") and "is_vtol" in self.fields("vehicle_status"):
            return bool(np.any(self.data("vehicle_status")["is_vtol"]))
        return False

    def info(self) -> dict[str, Any]:
        """Vehicle, software and size of the log, for reports."""
        msg = self.ulog.msg_info_dict
        return {
            "file": str(self.path),
            "duration_s": self.duration_s,
            "vehicle": self.vehicle_description(),
            "mav_type": self.mav_type(),
            "sys_name": msg.get("sys_name"),
            "ver_hw": msg.get("ver_hw"),
            "software": self.ulog.get_version_info_str(),
            "topics": len(self.topics()),
        }


def open_log(path: str | Path, topics: Sequence[str] | None = None) -> FlightLogFile:
    """Parse the ULog at ``path`` (only ``topics`` when given); LogError for anything unreadable."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: is a folder, not a ULog file")
    from pyulog import ULog  # after the checks a missing file fails without it
    from pyulog.core import ULogException

    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise LogError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if raw[:2] == b"\x1f\x8b":  # a gzip-compressed log (.ulg.gz)
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as exc:
            raise LogError(f"{path}: a gzip file that does not decompress ({exc})") from None
    if not raw:
        raise LogError(f"{path}: empty file, not a ULog file")
    if raw[: len(ULOG_MAGIC)] != ULOG_MAGIC[: len(raw)]:
        raise LogError(f"{path}: not a ULog file (it does not start with the ULog magic bytes)")
    if len(raw) < HEADER_SIZE:
        raise LogError(f"{path}: truncated ULog file ({len(raw)} bytes, shorter than the 16-byte header)")
    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink):  # pyulog prints its corruption notices
            ulog = ULog(io.BytesIO(raw), list(topics) if topics is not None else None)
    except (ULogException, struct.error, IndexError, KeyError, ValueError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: not a readable ULog file ({type(exc).__name__}: {exc})") from None
    if not ulog.data_list:
        whole, size = scan_messages(raw)
        cut = f"; the file is cut after {whole} of {size} bytes" if whole < size else ""
        raise LogError(f"{path}: the ULog file holds no logged data (empty, or truncated in its header or "
                       f"message definitions){cut}")
    integrity, last_us = assess(raw, ulog)
    log = FlightLogFile(path=path, ulog=ulog, integrity=integrity, last_us=last_us)
    log.warnings += integrity.problems(log.duration_s) + integrity.notes()
    return log
