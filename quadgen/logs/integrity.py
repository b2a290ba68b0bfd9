"""What a ULog lost before it reached us: a cut end, data pyulog could not parse, damaged timestamps.

``quadgen log``, ``replay`` and ``identify`` refuse a damaged log in one line (:func:`check`), or, with
``--force``, analyse what could be read under a warning; an analysis that then fails says that the
file is damaged (:func:`explain`).  The evidence, from pyulog and from the file's own framing:

- **corrupt**: pyulog's ``ULog.file_corruption`` flag (it met a message it could not parse: an unknown
  type, a size out of range, a data message of no subscription, and skipped ahead), the data messages
  of subscriptions the file never made (pyulog's ``_missing_message_ids``), or samples whose timestamps
  run backwards within a topic (bytes of a timestamp changed).  Those samples are dropped
  (:func:`drop_out_of_order`): left in, one of them made an 80 s log last 18e12 s.
- **truncated**: every message frame (3-byte header: uint16 size, uint8 type; ULog spec) is a valid
  ULog message up to the last, which runs past the end of the file (a writer that stopped: a crash, a
  full card).  When the file is also corrupt its framing is lost there, and only the corruption is said.
- **dropouts** (``ULog.dropouts``): the logger's own record that its buffer overflowed and it skipped
  data; the file is intact, so they are a warning, never a refusal.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from quadgen.logs.errors import LogError

if TYPE_CHECKING:
    from quadgen.logs.reader import FlightLogFile

__all__ = ["FORCE_HINT", "HEADER_SIZE", "Integrity", "add_force_arg", "assess", "check", "drop_out_of_order",
           "explain", "walk_frames"]

#: The ULog file header: 7 magic bytes, a version byte, the start timestamp (uint64).
HEADER_SIZE = 16
#: ULog message types (the spec's definitions and data sections): flags, format, info, info multiple,
#: parameter, parameter default, add/remove subscription, data, logging, tagged logging, sync, dropout.
MESSAGE_TYPES = frozenset(b"BFIMPQARDLCSO")
FORCE_HINT = "give --force to analyse what could be read"
#: A sample at either end of a topic whose gap to its neighbour exceeds this many of the topic's median
#: intervals (and MAX_END_GAP_S) carries a damaged timestamp.
END_GAP_INTERVALS = 1000
MAX_END_GAP_S = 60.0


@dataclass(frozen=True)
class FrameWalk:
    """The message frames after the header: bytes in whole frames, the file size, the first invalid frame."""

    whole: int
    size: int
    first_invalid: int | None = None


def walk_frames(data: bytes) -> FrameWalk:
    """Follow the frames from byte 16; ``whole`` is the end of the last frame inside the file, less than
    ``size`` when the last one is cut; ``first_invalid`` the offset of the first frame that is no ULog
    message (an unknown type or size 0), after which the sizes are noise."""
    n = len(data)
    pos, first_invalid = HEADER_SIZE, None
    while pos + 3 <= n:
        size, kind = struct.unpack_from("<HB", data, pos)
        if first_invalid is None and (size == 0 or kind not in MESSAGE_TYPES):
            first_invalid = pos
        end = pos + 3 + size
        if end > n:
            break
        pos = end
    return FrameWalk(whole=min(pos, n), size=n, first_invalid=first_invalid)


def _longest_non_decreasing(t: np.ndarray) -> np.ndarray:
    """Mask of a longest non-decreasing subsequence of ``t`` (patience sorting, O(n log n))."""
    tails: list[int] = []        # tails[k]: the value ending the best subsequence of length k + 1
    tail_at: list[int] = []      # its index
    parent = np.full(t.size, -1, dtype=np.intp)
    for i, v in enumerate(t.tolist()):
        k = bisect.bisect_right(tails, v)
        if k:
            parent[i] = tail_at[k - 1]
        if k == len(tails):
            tails.append(v)
            tail_at.append(i)
        else:
            tails[k], tail_at[k] = v, i
    keep = np.zeros(t.size, dtype=bool)
    i = tail_at[-1] if tail_at else -1
    while i >= 0:
        keep[i] = True
        i = parent[i]
    return keep


def _plausible_ends(t: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``keep`` less a first or last kept sample whose gap to its neighbour is implausibly long."""
    idx = np.nonzero(keep)[0]
    if idx.size < 3:
        return keep
    dt = np.diff(t[idx])
    limit = max(MAX_END_GAP_S * 1e6, END_GAP_INTERVALS * float(np.median(dt)))
    keep = keep.copy()
    if dt[-1] > limit:
        keep[idx[-1]] = False
    if dt[0] > limit:
        keep[idx[0]] = False
    return keep


def drop_out_of_order(ulog: Any, ends: bool = False) -> tuple[dict[str, int], int | None]:
    """Drop, in place, the samples of each topic whose timestamps break its order (keeping a longest
    ordered run; with ``ends`` also a first or last sample implausibly far from the rest).

    Returns (samples dropped per topic, the latest timestamp kept in µs; None when nothing was dropped)."""
    dropped: dict[str, int] = {}
    for d in ulog.data_list:
        t = np.asarray(d.data.get("timestamp", ()), dtype=np.int64)
        if t.size < 2:
            continue
        keep = _longest_non_decreasing(t) if np.any(np.diff(t) < 0) else np.ones(t.size, dtype=bool)
        if ends:
            keep = _plausible_ends(t, keep)
        if not keep.all():
            name = d.name if d.multi_id == 0 else f"{d.name}[{d.multi_id}]"
            dropped[name] = int(t.size - keep.sum())
            d.data = {k: np.asarray(v)[keep] for k, v in d.data.items()}
    if not dropped:
        return dropped, None
    last = [int(np.max(d.data["timestamp"])) for d in ulog.data_list if len(d.data.get("timestamp", ())) > 0]
    return dropped, max(last) if last else None


@dataclass(frozen=True)
class Integrity:
    """What was lost from one ULog file (see the module docstring)."""

    size: int
    whole: int
    first_invalid: int | None = None
    parse_errors: bool = False          # pyulog's file_corruption
    unknown_subscriptions: int = 0      # data messages of ids the file never subscribed (pyulog)
    out_of_order: dict[str, int] = field(default_factory=dict)
    dropouts: int = 0
    dropout_s: float = 0.0

    @property
    def corrupt(self) -> bool:
        return self.parse_errors or self.unknown_subscriptions > 0 or bool(self.out_of_order)

    @property
    def truncated(self) -> bool:
        return self.whole < self.size and not self.corrupt

    @property
    def damaged(self) -> bool:
        return self.corrupt or self.truncated

    def problems(self, read_s: float | None = None) -> list[str]:
        """One sentence per kind of damage (empty for an intact file)."""
        out = []
        if self.corrupt:
            parts = []
            if self.parse_errors or self.unknown_subscriptions:
                evidence = []
                if self.first_invalid is not None:
                    evidence.append(f"the first bad message at byte {self.first_invalid} of {self.size}")
                if self.unknown_subscriptions:
                    evidence.append(f"{self.unknown_subscriptions} message ids of no subscription")
                detail = f" ({'; '.join(evidence)})" if evidence else ""
                parts.append(f"pyulog could not parse part of its data{detail} and skipped it")
            if self.out_of_order:
                n = sum(self.out_of_order.values())
                worst = max(self.out_of_order, key=self.out_of_order.__getitem__)
                parts.append(f"{n} samples of {len(self.out_of_order)} topics (most in {worst}) had damaged "
                             "timestamps and were dropped")
            out.append("the file is corrupt: " + "; ".join(parts))
        if self.truncated:
            read = f"; read {read_s:.1f} s of data up to the cut" if read_s is not None else ""
            out.append(f"the file is truncated: its last message is cut at byte {self.whole} of {self.size}{read}")
        return out

    def notes(self) -> list[str]:
        """Warnings that are not damage of the file: the logger's own dropouts."""
        if not self.dropouts:
            return []
        return [f"the logger dropped data {self.dropouts} times ({self.dropout_s:.2f} s in all)"]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the flags and the evidence."""
        return {"corrupt": self.corrupt, "truncated": self.truncated, "size_bytes": self.size,
                "whole_bytes": self.whole, "first_invalid_byte": self.first_invalid,
                "parse_errors": self.parse_errors, "unknown_subscriptions": self.unknown_subscriptions,
                "out_of_order_samples": dict(self.out_of_order), "dropouts": self.dropouts,
                "dropout_s": self.dropout_s}


def assess(raw: bytes, ulog: Any) -> tuple[Integrity, int | None]:
    """The :class:`Integrity` of the file ``raw`` that pyulog parsed as ``ulog``, after dropping its
    out-of-order samples (:func:`drop_out_of_order`; at the ends too where pyulog found corruption).

    Returns it and the latest timestamp kept (µs) when samples were dropped, else None."""
    walk = walk_frames(raw)
    parse_errors = bool(ulog.file_corruption)
    unknown = len(getattr(ulog, "_missing_message_ids", ()) or ())
    dropped, last_us = drop_out_of_order(ulog, ends=parse_errors or unknown > 0)
    lost = sum(int(d.duration) for d in ulog.dropouts) / 1e3
    return Integrity(size=walk.size, whole=walk.whole, first_invalid=walk.first_invalid, parse_errors=parse_errors,
                     unknown_subscriptions=unknown, out_of_order=dropped, dropouts=len(ulog.dropouts),
                     dropout_s=lost), last_us


def check(log: FlightLogFile, force: bool) -> None:
    """LogError (one line: the file, its damage, the --force hint) for a damaged log unless ``force``."""
    problems = log.integrity.problems(log.duration_s)
    if problems and not force:
        raise LogError(f"{log.path}: {'; '.join(problems)}; {FORCE_HINT}")


@contextlib.contextmanager
def explain(log: FlightLogFile) -> Iterator[None]:
    """A LogError of the analysis of a damaged log (``--force``) ends with the damage, e.g. "no airborne
    segment ... (the file is truncated: ...)"."""
    try:
        yield
    except LogError as exc:
        problems = log.integrity.problems(log.duration_s)
        if not problems:
            raise
        raise LogError(f"{exc} ({'; '.join(problems)})") from None


def add_force_arg(parser: argparse.ArgumentParser) -> None:
    """--force: analyse a corrupt or truncated log (what could be read), under a warning."""
    parser.add_argument("--force", action="store_true",
                        help="analyse a corrupt or truncated log (what could be read, under a warning) "
                             "instead of refusing it")
