"""Error bounds of the compressed actor, per observation, from the values of a reference pass.

Two distances, each bounded along the values of a reference pass and the magnitudes of what
perturbs it (the way :mod:`quadgen.codegen.errorbound` bounds the float controller; docs/codegen.md):

- :func:`quantization_bound`: the compressed actor (:mod:`quadgen.codegen.actor_quant`, exact
  arithmetic) against the float actor (:func:`~quadgen.codegen.actor_arrays.actor_forward_numpy`).
  Layer by layer, with ``x`` the float actor's input of the layer, ``x~`` the compressed one's and
  ``dW = W~ - W`` the weight error (|dW_ji| <= scale_j unit / 2), both known exactly, so that the
  first term of ``a~ - a = dW x~ + W (x~ - x) + (b~ - b)`` is computed, not bounded:

      |a~ - a| <= E = |dW x~| + |W| |x~ - x| + |b~ - b|     (b~: the bias as stored, a half for layers 1-2)
      |tanh(a~) - tanh(a)| <= D = E (1 - tanh(max(0, |a| - E))^2)      (mean value theorem)
      |x~' - x'| <= D + 1 / (2 * 32767)                                (the Q15 rounding)

  with ``|x~ - x|`` for the observation its rounding to ``zq 2^(e - 14)`` (half a step) and the
  float32 rounding of the normalisation; exact (no first-order term dropped), as loose as the
  triangle inequality over 128 terms of ``|W| |x~ - x|`` is.
- :func:`float_bound`: the C (float32, its own tanh within :data:`TANH_MAX_ERROR`, every multiply-add
  fused) against the compressed reference.  The integer dot products are exact; each row's scaling
  rounds the integer's conversion and the fused multiply-add (``u |.|``, u = 2^-24); a Q15 rounding
  the C may take differently lies where ``32767 h`` is within ``32767 |dh|`` of a half-integer, and
  there the integer may differ by one (counted, and carried through the next layer's |q|).  First
  order in the roundings, as errorbound.py.

Both return ``(B, 5)`` bounds (NaN for an observation whose normalised value is not finite).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from quadgen.codegen.actor_arrays import check_arrays
from quadgen.codegen.actor_quant import H1_LEVELS, Z_BITS, CompressedActor, compress, dequantized, forward
from quadgen.codegen.errorbound import U_FLOAT

__all__ = ["TANH_MAX_ERROR", "float_bound", "quantization_bound"]

#: |quadgen_actor_tanhf(x) - tanh(x)| over the floats (measured 1.8e-7; tests/test_actor_export.py
#: asserts it over 4 million points and every power of two).
TANH_MAX_ERROR = 2.5e-7
#: Relative slack for the rounding of the bounds' own double arithmetic.
_SLACK = 1.0 + 1e-9


def _tanh_slope(a: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The largest 1 - tanh^2 on [a - e, a + e]."""
    return 1.0 - np.tanh(np.maximum(0.0, np.abs(a) - e)) ** 2


def _float_pass(arrays: Mapping[str, np.ndarray], obs: np.ndarray) -> tuple[np.ndarray, ...]:
    """(z, a1, a2, a3) of the float actor in double (eqs 24-25)."""
    a = {k: np.asarray(v, dtype=np.float64) for k, v in check_arrays(arrays).items()}
    z = (np.atleast_2d(np.asarray(obs, dtype=np.float32)).astype(np.float64) - a["obs_mean"]) * a["obs_scale"]
    a1 = z @ a["W1"].T + a["b1"]
    a2 = np.tanh(a1) @ a["W2"].T + a["b2"]
    a3 = np.tanh(a2) @ a["W3"].T + a["b3"]
    return z, a1, a2, a3


def quantization_bound(arrays: Mapping[str, np.ndarray], obs: np.ndarray,
                       actor: CompressedActor | None = None) -> np.ndarray:
    """Bound of |compressed actor - float actor| for each observation and action (module docstring)."""
    c = actor if actor is not None else compress(arrays)
    w = {k: np.asarray(v, dtype=np.float64) for k, v in check_arrays(arrays).items()}
    deq = dequantized(c)
    fw = forward(c, obs)
    z, a1, a2, a3 = _float_pass(arrays, obs)
    with np.errstate(all="ignore"):
        step = np.ldexp(1.0, fw.e - Z_BITS)[:, None]
        zt = fw.zq * step
        dz = 0.5 * step + 2.0 * U_FLOAT * (1.0 + U_FLOAT) * np.abs(z)  # rounding to zq, float32 normalisation
        half_q = 0.5 / H1_LEVELS
        x_err, x_c = dz, zt
        bound = np.full_like(a3, np.nan)
        for name, bias, a_f, x_next in (("W1", "b1", a1, fw.k1), ("W2", "b2", a2, fw.k2), ("W3", "b3", a3, None)):
            dw = deq[name] - w[name]
            db = np.abs(np.asarray(c.floats[bias], dtype=np.float64) - w[bias])  # a bias stored as a half
            e = (np.abs(x_c @ dw.T) + x_err @ np.abs(w[name]).T + db) * _SLACK
            d = e * _tanh_slope(a_f, e)
            if x_next is None:
                bound = d
            else:
                x_err, x_c = d + half_q, x_next / H1_LEVELS
    return np.where(np.isfinite(fw.out), bound, np.nan)


def _changed_integers(y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """How far rint may move when its argument ``y`` moves by at most ``w``: the half-integers in
    [y - w, y + w] (0 away from them, 1 near one)."""
    w = w * _SLACK + 1e-12
    return np.floor(y + w + 0.5) - np.floor(y - w + 0.5)


def float_bound(actor: CompressedActor | Mapping[str, np.ndarray], obs: np.ndarray,
                tanh_error: float = TANH_MAX_ERROR, u: float = U_FLOAT) -> np.ndarray:
    """Bound of |C actor - compressed reference| for each observation and action (module docstring)."""
    c = actor if isinstance(actor, CompressedActor) else compress(actor)
    fw = forward(c, obs)
    f = c.floats
    with np.errstate(all="ignore"):
        scale1 = c.scale["W1"].astype(np.float64)[None, :] * np.ldexp(1.0, fw.e - Z_BITS)[:, None]
        acc = (fw.a1 - f["b1"]) / np.where(scale1 != 0, scale1, 1.0)
        # Layer 1: the integer is exact (z and zq are computed as in the C); the scaling rounds.
        e = np.abs(scale1) * u * np.abs(acc) + u * np.abs(fw.a1) + 1e-30
        layers = (("W2", fw.a2, f["b2"]), ("W3", fw.a3, f["b3"]))
        a_prev = fw.a1
        for name, a_ref, bias in layers:
            dh = tanh_error + e * _tanh_slope(a_prev, e)
            moved = _changed_integers(H1_LEVELS * np.tanh(a_prev), H1_LEVELS * dh)
            s = np.abs(c.scale[name].astype(np.float64))
            dacc = moved @ np.abs(c.q[name].astype(np.float64)).T
            acc = (a_ref - bias) / np.where(s != 0, s, 1.0)
            e = s * (dacc + u * (np.abs(acc) + dacc)) + u * (np.abs(a_ref) + s * dacc) + 1e-30
            a_prev = a_ref
        bound = (tanh_error + e * _tanh_slope(a_prev, e)) * _SLACK
    return np.where(np.isfinite(fw.out), bound, np.nan)

