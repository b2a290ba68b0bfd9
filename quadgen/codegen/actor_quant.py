"""The deployed actor compressed for the flight controller: int8 and int4 weights, one float scale per row.

The scheme (docs/codegen.md, "The actor in int8 and int4"), a pure and deterministic function of the
float32 arrays of the weights file (:mod:`quadgen.codegen.actor_weights`, still the source of truth):

- each weight matrix of eqs 24-25 (``W1`` 128x12, ``W2`` 128x128, ``W3`` 5x128) is stored as
  integers ``q`` in [-Q, Q] with one float32 scale per output row: ``W_ji ~ scale_j unit q_ji`` with
  ``scale_j = float32(max_i |W_ji| / (Q unit))`` and ``q_ji = clip(rint(W_ji / (scale_j unit)), -Q,
  Q)`` (in double, round half to even; an all-zero row gets scale 0); ``Q`` is 127 (int8) for the
  first and last layers and 7 (int4, the weights of two rows in a byte: :func:`pack_int4`) for
  ``W2``, 87 % of the weights (:data:`BITS`; the robustness matrix flown with it differs from the float actor by
  under 0.01 % RMSE in every cell, bench/results/actor_compression.json);
- the inputs of the three integer layers are integers too: the normalised observation ``z`` (float32,
  as the C computes it) is rounded to ``zq = rint(z 2^(14 - e))`` with ``2^e`` the power of two above
  ``max_i |z_i|`` (per call; ``|zq| <= 2^14``), and the first hidden layer ``h1`` (a tanh) to
  ``k = rint(32767 h1)`` (Q15), and so the second ``h2``: every layer is an exact integer dot product
  of small integer weights and int16 inputs (two per ``smlad`` on the Cortex-M4F), scaled once per row
  (layer 1 by ``scale_j 2^(e - 14)``, layers 2 and 3 by ``scale_j``, their unit being 32767);
- the row scales and biases of layers 1 and 2 are IEEE half precision, a row's pair in one 32-bit
  word (:func:`pack_halves`; the M4F converts both with ``vcvtb``/``vcvtt``): each scale rounded *up*
  to a half after a power-of-two shift of its layer (:func:`half_shift`, so that the quantised weights
  stay within half a step and every scale is a normal half), each bias rounded to the nearest half
  (0 below 2^-14: no subnormal is stored); the robustness matrix flown with them moves less than the
  int4 weights do.  Layer 3's scales and biases, the observation normalisation and the training
  envelope stay float32 (202 numbers).

:func:`compressed_forward_numpy` is the reference of what the C computes (the integers exactly, the
rest in double) and :func:`policy` the same as a policy the simulator flies;
:mod:`quadgen.codegen.actor_bound` bounds how far it is from the float actor and the C from it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from quadgen.codegen.actor_arrays import (
    ALL_SHAPES,
    PLAUSIBLE_ABS,
    ActorArraysError,
    actor_forward_numpy,
    check_arrays,
)
from quadgen.codegen.actor_weights import PAPER_OBSERVATION, WeightsError
from quadgen.io.digest import DIGEST_KIND, arrays_digest

__all__ = ["BITS", "H1_LEVELS", "HALF_BIAS", "HALF_LAYERS", "HALF_TINY", "INT4_OFFSET", "INT4_PASS_PAIRS", "LAYERS",
           "PASS_ROWS", "Q_MAX", "Z_BITS", "Z_EMIN", "CompressedActor", "Forward", "ImplausibleWeights",
           "check_plausible", "compress", "compressed_forward_numpy", "dequantized", "forward", "h1_slot",
           "half_nearest", "half_shift", "half_up", "interleaved", "pack_halves", "pack_int4", "policy", "q_max",
           "quantize_rows", "quantize_with", "unpack_halves", "unpack_int4", "z_exponent"]

#: The int8 range used (symmetric: -128 is never stored).
Q_MAX = 127
#: Levels of the hidden layers' Q15 rounding: h -> rint(32767 h) / 32767.
H1_LEVELS = 32767
#: The normalised observation in integers below 2^14 (an int16 with room for the rounding up).
Z_BITS = 14
#: The smallest exponent e of the observation's power of two (below it every zq is 0 anyway).
Z_EMIN = -100
#: Layer-2 rows the C computes per pass of its outer loop (one group of :func:`h1_slot`).
PASS_ROWS = 4
#: Pairs of rows of an int4 matrix one inner loop computes (the :data:`PASS_ROWS` rows of a pass;
#: their bytes interleaved by them, :func:`pack_int4`).
INT4_PASS_PAIRS = PASS_ROWS // 2
#: The quantised matrices and the unit of the input each multiplies (1: z as a real; H1_LEVELS: the Q15
#: integers of h1 and h2), in the order of the network.
LAYERS: dict[str, float] = {"W1": 1.0, "W2": float(H1_LEVELS), "W3": float(H1_LEVELS)}
#: The layers whose row scales and biases are stored as half precision (:func:`pack_halves`).
HALF_LAYERS: tuple[str, ...] = ("W1", "W2")
#: Their biases by layer.
HALF_BIAS: dict[str, str] = {"W1": "b1", "W2": "b2"}
#: The smallest normal half, 2^-14: a bias below it is stored as 0, a scale below it as 2^-14.
HALF_TINY = 2.0 ** -14

#: Bits of each quantised matrix.  W2 holds 16,384 of the 18,560 weights; in int4 it costs the flights
#: of the robustness matrix under 0.01 % RMSE against the float actor (int8 everywhere: 0.004 %), and
#: the module 8 KB less flash.  Every layer in int4 (W1, the observation's, too) cost 0.058 %: W1 and W3 stay int8.
BITS: dict[str, int] = {"W1": 8, "W2": 4, "W3": 8}


def half_shift(scale: np.ndarray) -> int:
    """The power of two ``k`` a layer's scales are stored at (``scale 2^k`` as halves): the largest
    scale in [2^14, 2^15), far below the half's largest value, the others normal halves down to 2^-29
    of it; 0 for an all-zero layer."""
    peak = float(np.max(np.abs(np.asarray(scale, dtype=np.float64))))
    return 0 if peak == 0.0 else 14 - int(np.floor(np.log2(peak)))


def half_up(x: np.ndarray) -> np.ndarray:
    """Each value (>= 0) rounded up to a half (at least :data:`HALF_TINY` where it is positive)."""
    x = np.asarray(x, dtype=np.float64)
    h = x.astype(np.float16)
    h = np.where(h.astype(np.float64) < x, np.nextafter(h, np.float16(np.inf)), h)
    return np.where((x > 0) & (h.astype(np.float64) < HALF_TINY), np.float16(HALF_TINY), h).astype(np.float16)


def half_nearest(x: np.ndarray) -> np.ndarray:
    """Each value rounded to the nearest half, 0 where it is below :data:`HALF_TINY` in magnitude."""
    h = np.asarray(x, dtype=np.float64).astype(np.float16)
    return np.where(np.abs(h.astype(np.float64)) < HALF_TINY, np.float16(0.0), h).astype(np.float16)


def pack_halves(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(rows,) uint32 words: the bits of half ``lo`` in the low 16 bits, of ``hi`` in the high 16."""
    return (np.asarray(lo, dtype=np.float16).view(np.uint16).astype(np.uint32)
            | (np.asarray(hi, dtype=np.float16).view(np.uint16).astype(np.uint32) << 16))


def unpack_halves(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`pack_halves`: (lo, hi) as float16."""
    w = np.asarray(words, dtype=np.uint32)
    return (w & 0xFFFF).astype(np.uint16).view(np.float16), (w >> 16).astype(np.uint16).view(np.float16)


def q_max(name: str) -> int:
    """The largest |q| of matrix ``name``: 2^(bits - 1) - 1 (symmetric: the most negative code unused)."""
    return 2 ** (BITS[name] - 1) - 1


class ImplausibleWeights(WeightsError, ActorArraysError):
    """Actor parameters beyond :data:`~quadgen.codegen.actor_arrays.PLAUSIBLE_ABS` (refused when
    rendering the C)."""


def check_plausible(arrays: Mapping[str, np.ndarray]) -> None:
    """Raise :class:`ImplausibleWeights` naming the first parameter with |x| > :data:`PLAUSIBLE_ABS`."""
    for name in ALL_SHAPES:
        a = np.asarray(arrays[name], dtype=np.float64)
        bad = np.flatnonzero(~(np.abs(a) <= PLAUSIBLE_ABS))
        if bad.size:
            where = "".join(f"[{i}]" for i in np.unravel_index(bad[0], a.shape))
            raise ImplausibleWeights(f"actor parameter {name}{where} = {a.flat[bad[0]]:.6g} is beyond the "
                                     f"plausibility bound |x| <= {PLAUSIBLE_ABS:g} (docs/codegen.md)")


def quantize_rows(w: np.ndarray, unit: float = 1.0, qmax: int = Q_MAX) -> tuple[np.ndarray, np.ndarray]:
    """``(q int8 (rows, cols) in [-qmax, qmax], scale float32 (rows,))`` of a float32 matrix, one scale
    per row (see the module docstring): ``w_ji ~ scale_j * unit * q_ji`` within ``scale_j * unit / 2``."""
    peak = np.max(np.abs(np.asarray(w, dtype=np.float32).astype(np.float64)), axis=1)
    scale = (peak / (qmax * unit)).astype(np.float32)
    return quantize_with(w, unit, qmax, scale), scale


def quantize_with(w: np.ndarray, unit: float, qmax: int, scale: np.ndarray) -> np.ndarray:
    """``q`` (int8 in [-qmax, qmax]) of a float32 matrix for given row scales: ``rint(w / (scale unit))``,
    0 in a row of scale 0; within half a step wherever the scales are at least those of
    :func:`quantize_rows`."""
    step = np.asarray(scale, dtype=np.float32).astype(np.float64) * unit
    safe = np.where(step > 0, step, 1.0)
    w64 = np.asarray(w, dtype=np.float32).astype(np.float64)
    q = np.where(step[:, None] > 0, np.rint(w64 / safe[:, None]), 0.0)
    return np.clip(q, -qmax, qmax).astype(np.int8)


def h1_slot(j: int | np.ndarray) -> int | np.ndarray:
    """The storage order of the first hidden layer: bits 0 and 1 of the index swapped (its own
    inverse).  The C computes unit ``h1_slot(m)`` as its m-th (the rows of ``w1``, ``s1``, ``b1`` are
    stored in that order), so that its 32-bit words hold the pairs (h_4g, h_4g+2) and (h_4g+1, h_4g+3)
    that ``sxtb16`` and ``sxtb16 ror #8`` unpack from four consecutive int8 weights of layer 2; the
    observation's integers are stored in the same order."""
    return (j & ~3) | ((j & 1) << 1) | ((j >> 1) & 1)


def interleaved(q: np.ndarray, rows: int) -> np.ndarray:
    """``q`` (R, C) stored ``rows`` rows at a time, interleaved by groups of 4 columns: row ``p`` of the
    result (R / rows, C rows) holds, for each group ``g``, the 4 weights of rows ``p rows ... p rows +
    rows - 1`` in turn, so that the C loads the words of two rows at once (``ldrd``)."""
    n_rows, n_cols = q.shape
    return np.ascontiguousarray(
        q.reshape(n_rows // rows, rows, n_cols // 4, 4).transpose(0, 2, 1, 3).reshape(n_rows // rows, n_cols * rows))


#: The offset of the odd row's int4 weight in its byte (stored unsigned, 1 ... 15).
INT4_OFFSET = 8


def pack_int4(q: np.ndarray, pairs: int = INT4_PASS_PAIRS) -> np.ndarray:
    """An int4 matrix ``q`` (R, C; values in [-7, 7]) as the C stores it: one byte per column for each
    pair of rows (2k, 2k + 1), ``16 q[2k] + q[2k + 1] + 8`` (high nibble signed, low nibble offset to
    1 ... 15: a valid int8), the pairs ``pairs`` at a time interleaved by groups of 4 columns
    (:func:`interleaved`), as the int8 layers store rows.  The C multiplies each word with the Q15 input
    twice through ``sxtb16``: masked to its high nibbles (``16 q[2k]``) and whole (``16 q[2k] + q[2k + 1]
    + 8``), so the odd row's dot product is the difference less ``8 sum(h)``, with no unpacking."""
    q = np.asarray(q, dtype=np.int64)
    n_rows, n_cols = q.shape
    if n_cols % 4 or n_rows % (2 * pairs) or np.abs(q).max(initial=0) > 7:
        raise ValueError(f"an int4 matrix is ({2 * pairs}k, 4m) with |q| <= 7, got {q.shape}")
    by_pair = 16 * q[0::2] + q[1::2] + INT4_OFFSET
    return interleaved(by_pair.astype(np.int8), pairs)


def unpack_int4(stored: np.ndarray, n_rows: int, pairs: int = INT4_PASS_PAIRS) -> np.ndarray:
    """The inverse of :func:`pack_int4`: the int8 matrix of the stored bytes."""
    n_cols = stored.shape[1] // pairs
    by_pair = (np.asarray(stored, dtype=np.int64).reshape(n_rows // (2 * pairs), n_cols // 4, pairs, 4)
               .transpose(0, 2, 1, 3).reshape(n_rows // 2, n_cols))
    low = (by_pair & 0xF) - INT4_OFFSET
    high = (by_pair - (by_pair & 0xF)) // 16
    q = np.empty((n_rows, n_cols), dtype=np.int64)
    q[0::2], q[1::2] = high, low
    return q.astype(np.int8)


@dataclass(frozen=True)
class CompressedActor:
    """What the actor's C stores: per matrix the int8 ``q`` and its row scales (network order), the
    float32 rest, and the digest of the float arrays it was made from."""

    q: dict[str, np.ndarray]        # "W1", "W2", "W3" -> int8 (rows, cols), within +-q_max(name)
    scale: dict[str, np.ndarray]    # "W1", "W2", "W3" -> float32 (rows,); for HALF_LAYERS a half 2^-shift
    floats: dict[str, np.ndarray]   # obs_mean, obs_scale, b1, b2 (halves), b3, env_center, env_inv_halfwidth
    digest: str
    shift: dict[str, int] = field(default_factory=dict)  # HALF_LAYERS -> the power of two of their scales
    digest_kind: str = DIGEST_KIND

    def halves(self, name: str) -> np.ndarray:
        """The words of layer ``name`` (of :data:`HALF_LAYERS`): per row its scale 2^shift and its bias."""
        k = self.shift[name]
        lo = (self.scale[name].astype(np.float64) * 2.0 ** k).astype(np.float16)
        return pack_halves(lo, self.floats[HALF_BIAS[name]].astype(np.float16))

    def stored(self) -> dict[str, np.ndarray]:
        """Every array exactly as the C stores it, by its C name's suffix (``quadgen_actor_<name>``):
        ``w1`` and ``sb1`` (the rows' scale and bias halves, :meth:`halves`) in :func:`h1_slot` order,
        ``w2`` (int4, :func:`pack_int4`), ``sb2``, ``w3`` (its 5 rows interleaved), ``s3``, ``b3`` and
        the normalisation and envelope."""
        slots = h1_slot(np.arange(self.q["W1"].shape[0]))
        f = self.floats
        return {
            "obs_mean": f["obs_mean"], "obs_scale": f["obs_scale"],
            "env_center": f["env_center"], "env_inv_halfwidth": f["env_inv_halfwidth"],
            "w1": self.q["W1"][slots], "sb1": self.halves("W1")[slots],
            "w2": pack_int4(self.q["W2"]), "sb2": self.halves("W2"),
            "w3": interleaved(self.q["W3"], self.q["W3"].shape[0]), "s3": self.scale["W3"], "b3": f["b3"],
        }

    def data_bytes(self) -> int:
        """Bytes of the stored arrays (int8, packed int4, packed halves and float32)."""
        return int(sum(a.nbytes for a in self.stored().values()))


def compress(arrays: Mapping[str, np.ndarray]) -> CompressedActor:
    """The compressed actor of the float arrays (validated, then refused when implausible)."""
    a = check_arrays(arrays)
    check_plausible(a)
    q, scale, shift = {}, {}, {}
    floats = {k: v for k, v in a.items() if k not in LAYERS}
    for name, unit in LAYERS.items():
        q[name], scale[name] = quantize_rows(a[name], unit, q_max(name))
        if name in HALF_LAYERS:  # the scale rounded up to a half, the weights quantised again with it
            k = shift[name] = half_shift(scale[name])
            s = (half_up(scale[name].astype(np.float64) * 2.0 ** k).astype(np.float64) * 2.0 ** -k).astype(np.float32)
            q[name], scale[name] = quantize_with(a[name], unit, q_max(name), s), s
            floats[HALF_BIAS[name]] = half_nearest(a[HALF_BIAS[name]]).astype(np.float32)
    return CompressedActor(q, scale, floats, arrays_digest(a), shift)



def dequantized(actor: CompressedActor) -> dict[str, np.ndarray]:
    """The float64 weights ``scale_j unit q_ji`` (exact) of the compressed network, acting on ``zq
    2^(e - 14)`` and the Q15 hidden layers ``k / 32767``, with the float32 rest."""
    out: dict[str, np.ndarray] = dict(actor.floats)
    for name, unit in LAYERS.items():
        out[name] = actor.scale[name].astype(np.float64)[:, None] * unit * actor.q[name].astype(np.float64)
    return out


def z_exponent(z: np.ndarray) -> np.ndarray:
    """``e`` of each row of float32 ``z`` (B, 12): ``2^e`` is the power of two above ``max_i |z_i|``
    (from the exponent field, as the C reads it), at least ``2^Z_EMIN``."""
    zmax = np.max(np.abs(np.asarray(z, dtype=np.float32)), axis=-1)
    biased = (zmax.view(np.uint32) >> 23).astype(np.int64)
    return np.maximum(biased - 126, Z_EMIN)


@dataclass(frozen=True)
class Forward:
    """The compressed actor's pass on a batch, every intermediate value (network order, float64 but
    for the integers): what :mod:`quadgen.codegen.actor_bound` walks."""

    z: np.ndarray       # (B, 12) the normalised observation, float32 arithmetic as the C
    e: np.ndarray       # (B,) its exponent
    zq: np.ndarray      # (B, 12) its integers
    a1: np.ndarray      # (B, 128) layer-1 pre-activation
    k1: np.ndarray      # (B, 128) Q15 integers of h1 = tanh(a1)
    a2: np.ndarray      # (B, 128)
    k2: np.ndarray      # (B, 128) Q15 integers of h2 = tanh(a2)
    a3: np.ndarray      # (B, 5)
    out: np.ndarray     # (B, 5) actions, NaN for a non-finite normalised observation


def forward(actor: CompressedActor, obs: np.ndarray) -> Forward:
    """The compressed network of the module docstring on ``(B, 12)`` observations (see :class:`Forward`)."""
    f = actor.floats
    x = np.atleast_2d(np.asarray(obs, dtype=np.float32))
    with np.errstate(all="ignore"):
        z = (x - f["obs_mean"]) * f["obs_scale"]  # float32, two roundings, as the C
        finite = np.all(np.isfinite(z), axis=1)
        e = z_exponent(np.where(finite[:, None], z, 0.0).astype(np.float32))
        zq = np.rint(z.astype(np.float64) * np.ldexp(1.0, Z_BITS - e)[:, None])
        s1 = actor.scale["W1"].astype(np.float64)[None, :] * np.ldexp(1.0, e - Z_BITS)[:, None]
        a1 = s1 * (zq @ actor.q["W1"].T.astype(np.float64)) + f["b1"]
        k1 = np.rint(np.tanh(a1) * H1_LEVELS)
        a2 = actor.scale["W2"].astype(np.float64) * (k1 @ actor.q["W2"].T.astype(np.float64)) + f["b2"]
        k2 = np.rint(np.tanh(a2) * H1_LEVELS)
        a3 = actor.scale["W3"].astype(np.float64) * (k2 @ actor.q["W3"].T.astype(np.float64)) + f["b3"]
        out = np.where(finite[:, None], np.clip(np.tanh(a3), -1.0, 1.0), np.nan)
    return Forward(z, e, zq, a1, k1, a2, k2, a3, out)


def compressed_forward_numpy(actor: CompressedActor | Mapping[str, np.ndarray], obs: np.ndarray) -> np.ndarray:
    """The compressed actor's actions for ``(12,)`` or ``(B, 12)`` observations: the reference of what
    the C computes (its integers exactly, the rest in double: the C is within
    :func:`quadgen.codegen.actor_bound.float_bound` of it).  ``actor``: a :class:`CompressedActor` or
    the float arrays (compressed first)."""
    c = actor if isinstance(actor, CompressedActor) else compress(actor)
    out = forward(c, obs).out
    return out[0] if np.ndim(obs) == 1 else out


def policy(arrays: Mapping[str, np.ndarray], observation: str = PAPER_OBSERVATION,
           compressed: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """Observations (N, 12) -> actions (N, 5) of the deployed actor, for :func:`quadgen.sim.engine.runner.fly`:
    the compressed actor the C flies (``compressed``, :func:`compressed_forward_numpy`), else the float
    one (:func:`~quadgen.codegen.actor_arrays.actor_forward_numpy`).  ``observation``: the kind the
    actor was trained on (the flight computes it)."""
    if compressed:
        c = compress(arrays)

        def act(obs: np.ndarray) -> np.ndarray:
            return compressed_forward_numpy(c, obs)
    else:
        floats = check_arrays(arrays)

        def act(obs: np.ndarray) -> np.ndarray:
            return actor_forward_numpy(floats, obs)

    act.observation = observation  # type: ignore[attr-defined]
    return act
