"""Backend of the deployed actor: its compressed arrays printed as C for the flight controller.

``render_actor_c(arrays, source)`` turns the float arrays of ``Actor.export_arrays()`` (docs/CONTRACTS.md,
checked by :func:`quadgen.codegen.actor_arrays.check_arrays`) into ``quadgen_actor.h`` /
``quadgen_actor.c`` through the jinja2 templates ``templates/c/quadgen_actor.*.j2``.  The weights are
stored compressed (:mod:`quadgen.codegen.actor_quant`: int8, and int4 two a byte for layer 2, with one
float scale per row, the hidden layers in Q15): each stored byte as a decimal, each float as ``%.9g``
of its float32 value with an ``f`` suffix, which reads back bit-exactly.  The header carries the
digest of the float arrays the file was rendered from (``QUADGEN_ACTOR_WEIGHTS_DIGEST``), which
``quadgen codegen --check`` verifies the stored arrays against (:mod:`quadgen.codegen.actor_integrity`).
The C mirrors the network of eqs 24-25: normalise, three tanh layers, clip to [-1, 1]; non-finite
inputs or outputs give zeros (manual gains) and a status bit.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from quadgen.codegen.actor_arrays import N_ACT, N_H1, N_H2, N_OBS, num_params
from quadgen.codegen.actor_quant import (
    H1_LEVELS,
    INT4_OFFSET,
    INT4_PASS_PAIRS,
    PASS_ROWS,
    Z_BITS,
    Z_EMIN,
    CompressedActor,
    compress,
    h1_slot,
)
from quadgen.codegen.header import actor_source, do_not_edit
from quadgen.codegen.templating import environment

HEADER_TEMPLATE = "c/quadgen_actor.h.j2"
SOURCE_TEMPLATE = "c/quadgen_actor.c.j2"
#: Status bits of quadgen_actor_infer (quadgen_actor.h).
STATUS_BAD_INPUT = 1
STATUS_BAD_OUTPUT = 2
#: Groups of 4 columns per iteration of the inner loop of the int8 layer 3 (16 columns).
LAYER2_GROUPS = 4

#: Values per line of the float and of the int8 initialisers.
_FLOATS_PER_LINE = 6
_INTS_PER_LINE = 16
#: The C type of each dtype the compressed actor stores (its arrays: CompressedActor.stored()).
C_TYPES: dict[np.dtype, str] = {np.dtype(np.int8): "int8_t", np.dtype(np.uint32): "uint32_t",
                                 np.dtype(np.float32): "float"}


def c_float(value: float | np.floating) -> str:
    """One float32 as a C literal that reads back to exactly the same float32 (``%.9g`` + ``f``)."""
    v = np.float32(value)
    if not np.isfinite(v):
        raise ValueError(f"non-finite actor parameter {v!r}")
    text = f"{float(v):.9g}"
    if not any(c in text for c in ".en"):
        text += ".0"
    return text + "f"


def c_int(value: int | np.integer) -> str:
    """One integer as a C literal."""
    return str(int(value))


def c_word(value: int | np.integer) -> str:
    """One 32-bit word as an unsigned hex literal (two packed halves, actor_quant.pack_halves)."""
    return f"0x{int(value) & 0xFFFFFFFF:08X}u"


def c_initializer(array: np.ndarray, indent: str = "", literal: Callable[[object], str] | None = None,
                  per_line: int | None = None) -> str:
    """A nested-brace C initializer for a 1-D or 2-D array (one brace level per dimension): float32
    literals by default, integers for an integer array."""
    if literal is None:
        dtype = np.asarray(array).dtype
        integer = np.issubdtype(dtype, np.integer)
        literal = (c_word if dtype == np.uint32 else c_int) if integer else c_float  # type: ignore[assignment]
        per_line = per_line or (_INTS_PER_LINE if integer else _FLOATS_PER_LINE)
    per_line = per_line or _FLOATS_PER_LINE
    if array.ndim == 1:
        values = [literal(v) for v in array]  # type: ignore[misc]
        if len(values) <= per_line:
            return "{" + ", ".join(values) + "}"
        lines = [indent + "    " + ", ".join(values[i : i + per_line]) for i in range(0, len(values), per_line)]
        return "{\n" + ",\n".join(lines) + "\n" + indent + "}"
    if array.ndim == 2:
        rows = [indent + "    " + c_initializer(row, indent + "    ", literal, per_line) for row in array]
        return "{\n" + ",\n".join(rows) + "\n" + indent + "}"
    raise ValueError(f"only 1-D and 2-D arrays are printed, got shape {array.shape}")


def _context(c: CompressedActor) -> dict[str, object]:
    stored = c.stored()
    assert N_OBS % 4 == 0 and N_H1 % (4 * LAYER2_GROUPS) == 0 and N_H2 % (4 * LAYER2_GROUPS) == 0
    assert PASS_ROWS == 4  # the rows of a pass are one group of h1_slot
    assert INT4_PASS_PAIRS * 2 == PASS_ROWS  # the int4 layer's pass: two pairs of rows
    return {
        "n_obs": N_OBS, "n_h1": N_H1, "n_h2": N_H2, "n_act": N_ACT,
        "num_params": num_params({**c.floats, **c.q}),
        "rows2": PASS_ROWS, "groups2": LAYER2_GROUPS, "int4_offset": INT4_OFFSET, "h1_levels": H1_LEVELS,
        "z_bits": Z_BITS,
        "z_emin": Z_EMIN, "slot": h1_slot,
        "sb1_unit": c_float(2.0 ** -c.shift["W1"]), "sb2_unit": c_float(2.0 ** -c.shift["W2"]),
        "digest": c.digest, "digest_kind": c.digest_kind,
        "data_bytes": c.data_bytes(),
        "arrays": {name: {"type": C_TYPES[a.dtype], "dims": "".join(f"[{d}]" for d in a.shape),
                          "init": c_initializer(a)} for name, a in stored.items()},
    }


def render_actor_c(arrays: Mapping[str, np.ndarray], source: str) -> dict[str, str]:
    """``{"quadgen_actor.h": ..., "quadgen_actor.c": ...}`` for the given float actor arrays.

    ``source`` names the checkpoint the weights came from (a repository-relative path, a file name
    or a description, on one line); it is written into the do-not-edit line of each file.  Non-finite
    or implausible parameters are refused (:func:`quadgen.codegen.actor_quant.compress`).
    Deterministic byte for byte.
    """
    context = _context(compress(arrays))
    origin = actor_source(source)
    env = environment()
    return {
        "quadgen_actor.h": env.get_template(HEADER_TEMPLATE).render(
            context, header=do_not_edit(HEADER_TEMPLATE, origin)),
        "quadgen_actor.c": env.get_template(SOURCE_TEMPLATE).render(
            context, header=do_not_edit(SOURCE_TEMPLATE, origin)),
    }
