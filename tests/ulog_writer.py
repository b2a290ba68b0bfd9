"""A small ULog writer for tests: synthetic PX4 logs with chosen topics, fields and parameters.

Writes the ULog file format (docs.px4.io, "ULog File Format", version 1): the 16-byte header, the
flag bits, one format message per topic, info and parameter messages, one subscription per topic
and the data messages in time order.  Every field is a float32 array or scalar, a uint8, or the
uint64 ``timestamp`` (microseconds), which is enough for the topics quadgen reads.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"
_TYPES = {"float": ("<f", 4), "uint8_t": ("<B", 1), "int32_t": ("<i", 4), "uint64_t": ("<Q", 8)}


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


class Topic:
    """One topic: ``fields`` as (type, name, array length or 0) after the uint64 timestamp."""

    def __init__(self, name: str, fields: Sequence[tuple[str, str, int]], t_us: np.ndarray,
                 values: Mapping[str, np.ndarray]) -> None:
        self.name = name
        self.fields = list(fields)
        self.t_us = np.asarray(t_us, dtype=np.uint64)
        self.values = {k: np.asarray(v) for k, v in values.items()}
        for _ftype, fname, length in self.fields:
            v = self.values[fname]
            want = (self.t_us.size, length) if length else (self.t_us.size,)
            if v.shape != want:
                raise ValueError(f"{name}.{fname}: shape {v.shape}, expected {want}")

    def format_text(self) -> str:
        parts = ["uint64_t timestamp"]
        parts += [f"{t}[{n}] {f}" if n else f"{t} {f}" for t, f, n in self.fields]
        return f"{self.name}:" + ";".join(parts) + ";"

    def payload(self, i: int) -> bytes:
        out = [struct.pack("<Q", int(self.t_us[i]))]
        for ftype, fname, length in self.fields:
            code, _ = _TYPES[ftype]
            v = self.values[fname][i]
            if length:
                out.append(struct.pack("<" + code[1] * length, *[_cast(code, x) for x in v]))
            else:
                out.append(struct.pack(code, _cast(code, v)))
        return b"".join(out)


def _cast(code: str, x: object) -> object:
    return float(x) if code == "<f" else int(x)  # type: ignore[call-overload]


def ulog_bytes(topics: Sequence[Topic], params: Mapping[str, float | int] | None = None,
               info: Mapping[str, str] | None = None, start_us: int = 0) -> bytes:
    """The bytes of a ULog file holding ``topics``; integer parameters are int32, others float."""
    out = [MAGIC + b"\x01" + struct.pack("<Q", start_us)]
    out.append(_msg(b"B", bytes(16) + bytes(24)))
    for t in topics:
        out.append(_msg(b"F", t.format_text().encode()))
    for key, value in (info or {"sys_name": "PX4", "ver_hw": "QUADGEN_TEST"}).items():
        k = f"char[{len(value)}] {key}".encode()
        out.append(_msg(b"I", bytes([len(k)]) + k + value.encode()))
    for key, value in (params or {}).items():
        if isinstance(value, int):
            k, v = f"int32_t {key}".encode(), struct.pack("<i", value)
        else:
            k, v = f"float {key}".encode(), struct.pack("<f", float(value))
        out.append(_msg(b"P", bytes([len(k)]) + k + v))
    for msg_id, t in enumerate(topics):
        out.append(_msg(b"A", struct.pack("<BH", 0, msg_id) + t.name.encode()))
    events = [(int(t.t_us[i]), msg_id, i) for msg_id, t in enumerate(topics) for i in range(t.t_us.size)]
    events.sort()
    for _, msg_id, i in events:
        out.append(_msg(b"D", struct.pack("<H", msg_id) + topics[msg_id].payload(i)))
    return b"".join(out)


def write_ulog(path: str | Path, topics: Sequence[Topic], params: Mapping[str, float | int] | None = None,
               info: Mapping[str, str] | None = None) -> Path:
    """Write :func:`ulog_bytes` to ``path``."""
    path = Path(path)
    path.write_bytes(ulog_bytes(topics, params, info))
    return path
