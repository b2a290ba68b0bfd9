"""``quadgen codegen --check`` of the weights the actor's C carries, read back from its text.

The generated ``quadgen_actor.h`` carries the digest of the float arrays the actor was rendered from
(``QUADGEN_ACTOR_WEIGHTS_DIGEST``, :func:`quadgen.io.digest.arrays_digest`) and ``quadgen_actor.c`` the
compressed arrays (:mod:`quadgen.codegen.actor_quant`).  :func:`check_actor_c` parses every array back
from the text as C reads it (int8 decimals, float32 literals) and checks, in this order, that

1. the header's digest is the digest of the weights codegen bakes (the shipped weights file,
   ``quadgen/data/default_agent.pt.actor.json``, or the fixed-seed random actor), and
2. the stored arrays are exactly (bit for bit) the compression of those weights,

so a weight edited by hand or corrupted in ``generated/c`` is named in one line even where the rest of
the file was regenerated around it.  Only numpy and the standard library: ``--check`` needs no torch.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from quadgen.codegen.actor_c import c_float, c_int
from quadgen.codegen.actor_quant import compress
from quadgen.codegen.actor_weights import ActorWeights
from quadgen.codegen.paths import repo_relative

__all__ = ["ActorCError", "check_actor_c", "embedded_digest", "parse_arrays"]

_ARRAY = re.compile(r"static const (int8_t|uint32_t|float) quadgen_actor_(\w+)((?:\[\d+\])+)"
                    r"(?: QUADGEN_ACTOR_WORD_ALIGNED)? = (\{[^;]*\});")
_DIGEST = re.compile(r'#define QUADGEN_ACTOR_WEIGHTS_DIGEST(_KIND)? "([^"]*)"')
_INT = re.compile(r"^-?\d+$")
_HEX = re.compile(r"^0x[0-9A-F]{8}u$")
_FLOAT = re.compile(r"^-?(\d+\.?\d*|\.\d+)(e[-+]?\d+)?f$")


class ActorCError(ValueError):
    """Actor C text that is not what codegen writes (an array missing or not parseable)."""


def embedded_digest(header: str) -> tuple[str | None, str | None]:
    """``(kind, digest)`` the actor header carries (None where a line is missing)."""
    found = {kind: value for kind, value in _DIGEST.findall(header)}
    return found.get("_KIND"), found.get("")


def parse_arrays(source: str) -> dict[str, np.ndarray]:
    """Every ``static const int8_t|uint32_t|float quadgen_actor_<name>[..]`` of the actor's C, as C reads it."""
    out: dict[str, np.ndarray] = {}
    for ctype, name, dims, body in _ARRAY.findall(source):
        shape = tuple(int(d) for d in re.findall(r"\d+", dims))
        tokens = [t for t in re.split(r"[\s{},]+", body) if t]
        if ctype == "int8_t":
            if not all(_INT.match(t) for t in tokens):
                raise ActorCError(f"quadgen_actor_{name} holds a value that is not an integer")
            values = np.array([int(t) for t in tokens], dtype=np.int64)
            if values.size and (values.min() < -128 or values.max() > 127):
                raise ActorCError(f"quadgen_actor_{name} holds a value outside int8")
            array = values.astype(np.int8)
        elif ctype == "uint32_t":
            if not all(_HEX.match(t) for t in tokens):
                raise ActorCError(f"quadgen_actor_{name} holds a value that is not a 32-bit hex literal")
            array = np.array([int(t[2:-1], 16) for t in tokens], dtype=np.uint32)
        else:
            if not all(_FLOAT.match(t) for t in tokens):
                raise ActorCError(f"quadgen_actor_{name} holds a value that is not a float literal")
            array = np.array([np.float32(float(t[:-1])) for t in tokens], dtype=np.float32)
        if array.size != int(np.prod(shape)):
            raise ActorCError(f"quadgen_actor_{name}{dims} holds {array.size} values")
        out[name] = array.reshape(shape)
    return out


def _index(flat: int, shape: tuple[int, ...]) -> str:
    return "".join(f"[{i}]" for i in np.unravel_index(flat, shape))


def check_actor_c(c_dir: Path, actor: ActorWeights, weights_name: str) -> str | None:
    """One line naming what is wrong with the weights of ``c_dir/quadgen_actor.{h,c}`` against
    ``actor`` (``weights_name``: where its weights come from, for the message), or None when they
    are its compression exactly (or the files are missing: the file comparison names those)."""
    header, source = Path(c_dir) / "quadgen_actor.h", Path(c_dir) / "quadgen_actor.c"
    if not header.is_file() or not source.is_file():
        return None
    fix = "run `make codegen`"
    kind, digest = embedded_digest(header.read_text(encoding="utf-8", errors="replace"))
    compressed = compress(actor.arrays)
    if digest is None or kind is None:
        return f"{repo_relative(header)} carries no weights digest (QUADGEN_ACTOR_WEIGHTS_DIGEST): {fix}"
    if (kind, digest) != (compressed.digest_kind, compressed.digest):
        return (f"{repo_relative(header)} was rendered from the weights {kind}:{digest[:16]}..., but {weights_name} "
                f"holds {compressed.digest_kind}:{compressed.digest[:16]}...: the actor C is stale; {fix}")
    try:
        got = parse_arrays(source.read_text(encoding="utf-8", errors="replace"))
    except ActorCError as exc:
        return f"{repo_relative(source)}: {exc}: not what codegen writes; {fix}"
    for name, w in compressed.stored().items():
        g = got.get(name)
        if g is None or g.shape != w.shape or g.dtype != w.dtype:
            return f"{repo_relative(source)}: quadgen_actor_{name} is missing or has another shape: {fix}"
        bits_g = g.view(np.uint32) if g.dtype == np.float32 else g
        bits_w = w.view(np.uint32) if w.dtype == np.float32 else w
        bad = np.flatnonzero(bits_g.ravel() != bits_w.ravel())
        if bad.size:
            i = int(bad[0])
            literal = c_float if w.dtype == np.float32 else c_int
            where = f"quadgen_actor_{name}{_index(i, w.shape)}"
            return (f"{repo_relative(source)}: {where} is {literal(g.ravel()[i])}, not {literal(w.ravel()[i])}, "
                    f"the compression of the weights {digest[:16]}... ({weights_name}) its header names "
                    f"({bad.size} value(s) differ): edited by hand or corrupted; {fix}")
    return None
