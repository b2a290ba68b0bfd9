"""Armed and airborne intervals of a flight log, and the ``--from``/``--to`` window.

PX4 publishes its state topics when they change (and at a low rate otherwise), so each sample's
value holds until the next one; the last holds to the end of the log.

- armed: ``actuator_armed.armed``, else ``vehicle_status.arming_state == 2`` (ARMED);
- airborne: armed and ``vehicle_land_detected.landed`` false.  Where the land detector also logs
  ``maybe_landed`` and ``ground_contact`` they count as "not airborne" too for the identification
  (:func:`flying_mask`), whose model holds only off the ground.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from quadgen.io.inputs import nonneg_float
from quadgen.logs.errors import LogError
from quadgen.logs.reader import FlightLogFile

__all__ = [
    "Segment",
    "add_window_args",
    "Window",
    "airborne_segments",
    "armed_segments",
    "clip_segments",
    "flying_mask",
    "intervals_of",
    "mask_of",
    "total_s",
]

ARMING_STATE_ARMED = 2


@dataclass(frozen=True)
class Segment:
    """A time interval [start, end] in seconds since the log's start."""

    start: float
    end: float

    @property
    def duration(self) -> float:
        """Length in s."""
        return self.end - self.start

    def to_dict(self) -> dict[str, float]:
        """{"start_s", "end_s", "duration_s"}."""
        return {"start_s": self.start, "end_s": self.end, "duration_s": self.duration}


@dataclass(frozen=True)
class Window:
    """The part of the log the user asked for (``--from``/``--to``, s since the log's start)."""

    start: float | None = None
    end: float | None = None

    def __post_init__(self) -> None:
        for name, v in (("--from", self.start), ("--to", self.end)):
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise LogError(f"{name} must be a finite number of seconds >= 0 (since the log's start), got {v!r}")
        if self.start is not None and self.end is not None and not self.end > self.start:
            raise LogError(f"--to ({self.end:g} s) must be after --from ({self.start:g} s)")

    def describe(self) -> str:
        """The window as the user gave it: ``--from 5 --to 20 s``, ``--from 100 s``, ``the whole log``."""
        given = [f"{name} {v:g}" for name, v in (("--from", self.start), ("--to", self.end)) if v is not None]
        return " ".join(given) + " s" if given else "the whole log"

    def bounds(self, log: FlightLogFile) -> Segment:
        """The window clipped to the log; LogError when it lies outside the log."""
        lo = 0.0 if self.start is None else float(self.start)
        hi = log.duration_s if self.end is None else float(self.end)
        lo, hi = max(lo, 0.0), min(hi, log.duration_s)
        if not hi > lo:
            raise LogError(f"{log.path}: the window {self.describe()} holds no data "
                           f"(the log spans 0 to {log.duration_s:.1f} s)")
        return Segment(lo, hi)


def intervals_of(t: np.ndarray, state: np.ndarray, t_end: float) -> list[Segment]:
    """Intervals where a sampled boolean ``state`` holds true, each sample holding to the next."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(state, dtype=bool)
    out: list[Segment] = []
    start = None
    for ti, si in zip(t, s, strict=True):
        if si and start is None:
            start = float(ti)
        elif not si and start is not None:
            out.append(Segment(start, float(ti)))
            start = None
    if start is not None and t_end > start:
        out.append(Segment(start, float(t_end)))
    return [seg for seg in out if seg.duration > 0]


def _intersect(a: list[Segment], b: list[Segment]) -> list[Segment]:
    out = []
    for x in a:
        for y in b:
            lo, hi = max(x.start, y.start), min(x.end, y.end)
            if hi > lo:
                out.append(Segment(lo, hi))
    return out


def clip_segments(segments: list[Segment], window: Segment) -> list[Segment]:
    """The parts of ``segments`` inside ``window``."""
    return _intersect(segments, [window])


def armed_segments(log: FlightLogFile) -> list[Segment]:
    """Intervals where the vehicle is armed (LogError when the log has no arming state)."""
    if log.has("actuator_armed") and "armed" in log.fields("actuator_armed"):
        return intervals_of(log.times("actuator_armed"), log.data("actuator_armed")["armed"] != 0, log.duration_s)
    if log.has("vehicle_status") and "arming_state" in log.fields("vehicle_status"):
        state = log.data("vehicle_status")["arming_state"] == ARMING_STATE_ARMED
        return intervals_of(log.times("vehicle_status"), state, log.duration_s)
    raise LogError(f"{log.path}: the armed segments need actuator_armed.armed or vehicle_status.arming_state, "
                   "which the log does not have")


def airborne_segments(log: FlightLogFile) -> list[Segment]:
    """Armed intervals where the land detector says "not landed" (LogError without a land detector)."""
    log.require({"vehicle_land_detected": ("landed",)}, "the airborne segments")
    flying = intervals_of(log.times("vehicle_land_detected"), log.data("vehicle_land_detected")["landed"] == 0,
                          log.duration_s)
    return _intersect(armed_segments(log), flying)


def mask_of(segments: list[Segment], t: np.ndarray) -> np.ndarray:
    """True at the times ``t`` that lie inside one of ``segments``."""
    t = np.asarray(t, dtype=float)
    m = np.zeros(t.shape, dtype=bool)
    for s in segments:
        m |= (t >= s.start) & (t <= s.end)
    return m


def flying_mask(log: FlightLogFile, t: np.ndarray, margin_s: float = 1.0) -> np.ndarray:
    """True at times ``t`` well inside an airborne segment: at least ``margin_s`` from any sample
    where the land detector reports landed, maybe landed or ground contact (take-off and touchdown,
    when the ground still carries part of the weight, are left out)."""
    t = np.asarray(t, dtype=float)
    d = log.data("vehicle_land_detected")
    tl = log.times("vehicle_land_detected")
    ground = np.asarray(d["landed"], dtype=bool)
    for key in ("maybe_landed", "ground_contact"):
        if key in d:
            ground = ground | np.asarray(d[key], dtype=bool)
    ok = mask_of(intervals_of(tl, ~ground, log.duration_s), t) & mask_of(armed_segments(log), t)
    end = float(t[-1]) if t.size else 0.0
    shrunk = [Segment(s.start + margin_s, s.end - margin_s) for s in intervals_of(t, ok, end)]
    return mask_of([s for s in shrunk if s.duration > 0], t)


def total_s(segments: list[Segment]) -> float:
    """Summed duration (s)."""
    return float(sum(s.duration for s in segments))


def add_window_args(parser: argparse.ArgumentParser) -> None:
    """--from / --to (seconds since the log's start), the window of the three log commands (:class:`Window`)."""
    parser.add_argument("--from", dest="t_from", type=nonneg_float, metavar="T0",
                        help="start of the analysed window, s since the log's start (>= 0)")
    parser.add_argument("--to", dest="t_to", type=nonneg_float, metavar="T1",
                        help="end of the analysed window, s since the log's start (after --from)")
