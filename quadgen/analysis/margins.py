"""Frequency response and stability margins of the loops of the discrete closed loop
(:mod:`quadgen.analysis.linearize`), one loop at a time (python-control) or a batch of loops at once.

Loop transfer at the plant input.  The loop is cut between the motors and the plant's input, in the
thrust/torque coordinates of the four motor thrusts: the plant input (T_1..T_4) is written as
(T_total, M_p, M_q, M_r) through the allocation of eq (5) (invertible, so this is a change of basis of
the motor inputs, not an extra block).  For channel j (roll M_p, pitch M_q, yaw M_r, collective thrust
T_total: the altitude loop) the plant receives an external input w in channel j while the other three
stay connected; the output is what the motors deliver in channel j.  The motor lag is the same scalar
filter on every motor, so it commutes with the allocation and cutting before or after it gives the same
loop.  With G_j(z) the transfer from w to that output, the loop in negative-feedback form is L_j = -G_j
(the closed loop is w = output), and ``control.stability_margins(L_j)`` gives its gain and phase margins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from quadgen.analysis.linearize import CHANNELS, channel_vector, trim_jacobians
from quadgen.analysis.trim import TrimPoint
from quadgen.model.params import Params

if TYPE_CHECKING:
    import control


def loop_state_space(trim: TrimPoint, params: Params, channel: str, gains: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_o, B_o, C_o) of G_j, the transfer from the plant's input in ``channel`` (roll, pitch, yaw
    torque or collective thrust) to what the motors deliver in that channel, the other channels closed
    (L_j = -G_j)."""
    e = channel_vector(channel)
    fns = trim_jacobians(trim, params)
    k = trim.gains if gains is None else np.asarray(gains, dtype=float)
    a_o, b_o, c_o = fns.loop(trim.s, trim.ref, k, trim.rotation, trim.lag, e)
    return np.asarray(a_o), np.asarray(b_o), np.asarray(c_o)


def loop_transfer(trim: TrimPoint, params: Params, channel: str, gains: np.ndarray | None = None
                  ) -> control.StateSpace:
    """L_j(z) = -C_o (zI - A_o)^-1 B_o, the loop broken at the plant input in ``channel`` (see module
    docstring), negative-feedback convention (closed loop 1 / (1 + L_j)), discrete with dt."""
    import control

    a_o, b_o, c_o = loop_state_space(trim, params, channel, gains)
    sym = "T" if channel == "thrust" else "M"
    return control.StateSpace(a_o, b_o, -c_o, np.zeros((1, 1)), trim.dt, inputs=[f"{sym}_{channel}_in"],
                              outputs=[f"{sym}_{channel}_cmd"], name=f"L_{channel}_{trim.name}")


@dataclass(frozen=True)
class Margins:
    """Margins of one loop.  Gain margins are factors in dB, positive for a stable loop: ``upper`` how
    much the loop gain may grow before instability, ``lower`` how much it may shrink (the conditionally
    stable position loop through the attitude); ``gain_margin_db`` the smaller of the two.  Phase
    margin: the one of smallest magnitude over the gain crossovers."""

    channel: str
    upper_gain_margin_db: float
    lower_gain_margin_db: float
    gain_margin_db: float
    phase_margin_deg: float
    w_upper_rad_s: float       # phase crossover of the upper margin
    w_lower_rad_s: float       # phase crossover of the lower margin
    w_gain_crossover_rad_s: float
    stability_margin: float    # min |1 + L|

    def as_dict(self) -> dict[str, float | str | None]:
        """JSON-friendly (inf and NaN -> None)."""
        out: dict[str, float | str | None] = {"channel": self.channel}
        for k, v in self.__dict__.items():
            if k != "channel":
                out[k] = float(v) if math.isfinite(v) else None
        return out


def frequency_grid(dt: float, n: int = 600, w_min: float = 1e-2, nyquist: bool = True) -> np.ndarray:
    """Log-spaced frequencies (rad/s) from w_min to the Nyquist frequency pi/dt (included when
    ``nyquist``, else stopping just below it)."""
    top = math.pi / dt if nyquist else 0.9999 * math.pi / dt
    return np.logspace(math.log10(w_min), math.log10(top), n)


def batch_frequency_response(a: np.ndarray, b: np.ndarray, c: np.ndarray, z: np.ndarray,
                             chunk_bytes: int = 48 * 2**20) -> np.ndarray:
    """L_p(z_f) = -c_p (z_f I - a_p)^-1 b_p for P SISO loops at F shared points: (P, F).

    ``a`` (P, n, n), ``b`` (P, n), ``c`` (P, n).  Batched LAPACK solves, chunked to bound memory."""
    a, b, c = np.asarray(a), np.asarray(b), np.asarray(c)
    n = a.shape[-1]
    eye = np.eye(n)
    z = np.asarray(z, dtype=complex)
    p = a.shape[0]
    f = z.shape[0]
    per = max(1, chunk_bytes // (f * n * n * 16))
    out = np.empty((p, f), dtype=complex)
    for i in range(0, p, per):
        sl = slice(i, min(p, i + per))
        m = z[None, :, None, None] * eye - a[sl, None]
        rhs = np.broadcast_to(b[sl, None, :, None], m.shape[:-1] + (1,))
        x = np.linalg.solve(m, rhs)[..., 0]
        out[sl] = -np.einsum("pn,pfn->pf", c[sl], x)
    return out


def pointwise_frequency_response(a: np.ndarray, b: np.ndarray, c: np.ndarray, z: np.ndarray) -> np.ndarray:
    """L_p(z_p) = -c_p (z_p I - a_p)^-1 b_p for one point z_p per loop p: (P,)."""
    n = a.shape[-1]
    m = np.asarray(z, dtype=complex)[:, None, None] * np.eye(n) - a
    x = np.linalg.solve(m, np.asarray(b, dtype=complex)[:, :, None])[..., 0]
    return -np.einsum("pn,pn->p", c, x)


class LoopSet:
    """P discrete SISO loops L_p(z), evaluated on a shared grid or at one point per loop."""

    size: int

    def grid(self, z: np.ndarray) -> np.ndarray:
        """L_p(z_f): (P, F)."""
        raise NotImplementedError

    def at(self, idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        """L_{idx_k}(z_k): (K,)."""
        raise NotImplementedError


class StateSpaceLoops(LoopSet):
    """L_p = -c_p (zI - a_p)^-1 b_p by batched linear solves (any a_p, defective or not)."""

    def __init__(self, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
        self.a, self.b, self.c = np.asarray(a, float), np.asarray(b, float), np.asarray(c, float)
        self.size = self.a.shape[0]

    def grid(self, z: np.ndarray) -> np.ndarray:
        return batch_frequency_response(self.a, self.b, self.c, z)

    def at(self, idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        return pointwise_frequency_response(self.a[idx], self.b[idx], self.c[idx], z)


class ClosedLoopModalLoops(LoopSet):
    """Loops cut from a closed loop, in modal form.

    With the cut loop (A_o, b, c) and the closed loop A_cl = A_o + b c (the cut reconnected), the
    Sherman-Morrison identity gives c (zI - A_o)^-1 b = g / (1 + g), g(z) = c (zI - A_cl)^-1 b =
    sum_i r_i / (z - lambda_i) over the closed-loop eigenvalues (r_i = (c V)_i (V^-1 b)_i).  The
    closed loop of a stable point is diagonalisable with well-separated modes, unlike A_o, whose
    rigid-body integrators form Jordan blocks at z = 1; one eigendecomposition then serves every
    channel and every frequency.  Points whose eigenvector matrix is ill-conditioned (cond > 1e8) are
    evaluated by solves instead."""

    def __init__(self, a_cl: np.ndarray, b: np.ndarray, c: np.ndarray, cond_max: float = 1e8) -> None:
        """``a_cl`` (P, n, n) closed loops; ``b``, ``c`` (P, m, n): m cut channels per closed loop."""
        a_cl, b, c = np.asarray(a_cl, float), np.asarray(b, float), np.asarray(c, float)
        p, m, n = b.shape
        self.m = m
        self.size = p * m
        lam, vec = np.linalg.eig(a_cl)
        with np.errstate(all="ignore"):
            vinv = np.linalg.inv(vec)
            cond = np.linalg.norm(vec, axis=(1, 2)) * np.linalg.norm(vinv, axis=(1, 2))
        cv = np.einsum("pmn,pnk->pmk", c, vec)
        vb = np.einsum("pkn,pmn->pmk", vinv, b)
        self.lam = np.repeat(lam, m, axis=0)                          # (P m, n)
        self.res = (cv * vb).reshape(p * m, n)
        self.bad = np.repeat(~np.isfinite(cond) | (cond > cond_max), m)
        a_o = a_cl[:, None] - b[..., :, None] * c[..., None, :]       # (P, m, n, n)
        self.fallback = StateSpaceLoops(a_o.reshape(p * m, n, n), b.reshape(p * m, n), c.reshape(p * m, n))

    @staticmethod
    def _cut(g: np.ndarray) -> np.ndarray:
        return -g / (1.0 + g)

    def grid(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=complex)
        g = np.einsum("pn,pfn->pf", self.res, 1.0 / (z[None, :, None] - self.lam[:, None, :]))
        out = self._cut(g)
        if np.any(self.bad):
            idx = np.nonzero(self.bad)[0]
            out[idx] = batch_frequency_response(self.fallback.a[idx], self.fallback.b[idx], self.fallback.c[idx], z)
        return out

    def at(self, idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=complex)
        g = np.sum(self.res[idx] / (z[:, None] - self.lam[idx]), axis=1)
        out = self._cut(g)
        bad = self.bad[idx]
        if np.any(bad):
            out[bad] = self.fallback.at(idx[bad], z[bad])
        return out


@dataclass(frozen=True)
class BatchMargins:
    """Margins of P loops (arrays (P,)).  Gain margins as factors >= 1 in dB >= 0 for a stable loop:
    ``upper_db`` how much the loop gain may grow (phase crossings with |L| < 1, the Nyquist point
    included), ``lower_db`` how much it may shrink (crossings with |L| > 1); ``gm_db`` the smaller of
    the two; inf where there is no such crossing.  ``pm_deg``: the phase margin of smallest
    magnitude over the gain crossings (inf where |L| never crosses 1)."""

    upper_db: np.ndarray
    lower_db: np.ndarray
    pm_deg: np.ndarray
    w_upper: np.ndarray
    w_lower: np.ndarray
    w_pm: np.ndarray

    @property
    def gm_db(self) -> np.ndarray:
        """Smallest gain margin (dB, either direction)."""
        return np.minimum(self.upper_db, self.lower_db)


def _refine(fun, loops: LoopSet, dt: float, idx: np.ndarray, lo: np.ndarray, hi: np.ndarray,
            iters: int = 40) -> np.ndarray:
    """Bisection in log-frequency of the sign change of fun(L) on brackets [lo, hi] of loops idx."""
    lo, hi = np.log(lo), np.log(hi)
    f_lo = fun(loops.at(idx, np.exp(1j * np.exp(lo) * dt)))
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        f_mid = fun(loops.at(idx, np.exp(1j * np.exp(mid) * dt)))
        left = np.sign(f_mid) == np.sign(f_lo)
        lo = np.where(left, mid, lo)
        f_lo = np.where(left, f_mid, f_lo)
        hi = np.where(left, hi, mid)
    return np.exp(0.5 * (lo + hi))


def batch_margins(loops: LoopSet, dt: float, n_grid: int = 300, w_min: float = 1e-2) -> BatchMargins:
    """Gain and phase margins of a set of discrete loops (negative-feedback convention), vectorised.

    A log grid from w_min to Nyquist brackets every crossing (|L| = 1 for the phase margin,
    angle(-L) = 0 with Re L < 0 for the gain margin); each bracket is refined by bisection in
    log-frequency (40 halvings: the crossing frequency to 1e-12 relative).  The Nyquist point z = -1,
    where L is real, counts as a phase crossover when L(-1) < 0.  Cross-checked against
    ``control.stability_margins`` in tests/test_linearize.py."""
    p = loops.size
    w = frequency_grid(dt, n_grid, w_min, nyquist=False)
    resp = loops.grid(np.exp(1j * w * dt))
    upper = np.full(p, np.inf)
    lower = np.full(p, np.inf)
    w_up = np.full(p, np.nan)
    w_lo = np.full(p, np.nan)
    pm = np.full(p, np.inf)
    w_pm = np.full(p, np.nan)

    # Phase crossovers: angle(-L) changes sign where L crosses the negative real axis.
    arg = np.angle(-resp)
    pi_, ki = np.nonzero(np.diff(np.sign(arg), axis=1) != 0)
    keep = np.abs(arg[pi_, ki] - arg[pi_, ki + 1]) < np.pi      # not the jump through the positive axis
    pi_, ki = pi_[keep], ki[keep]
    if pi_.size:
        wc = _refine(lambda r: np.angle(-r), loops, dt, pi_, w[ki], w[ki + 1])
        with np.errstate(divide="ignore"):
            db = -20 * np.log10(np.abs(loops.at(pi_, np.exp(1j * wc * dt))))
        for j in range(pi_.size):
            q = pi_[j]
            if 0 <= db[j] < upper[q]:
                upper[q], w_up[q] = db[j], wc[j]
            elif db[j] < 0 and -db[j] < lower[q]:
                lower[q], w_lo[q] = -db[j], wc[j]
    # The Nyquist point.
    l_nyq = loops.at(np.arange(p), -np.ones(p)).real
    with np.errstate(divide="ignore"):
        db_nyq = -20 * np.log10(np.abs(l_nyq))
    neg = l_nyq < 0
    up_n = neg & (db_nyq >= 0) & (db_nyq < upper)
    upper[up_n], w_up[up_n] = db_nyq[up_n], math.pi / dt
    lo_n = neg & (db_nyq < 0) & (-db_nyq < lower)
    lower[lo_n], w_lo[lo_n] = -db_nyq[lo_n], math.pi / dt

    # Gain crossovers: log|L| changes sign.
    with np.errstate(divide="ignore"):
        lm = np.log(np.abs(resp))
    pi_, ki = np.nonzero(np.diff(np.sign(lm), axis=1) != 0)
    if pi_.size:
        wc = _refine(lambda r: np.log(np.abs(r)), loops, dt, pi_, w[ki], w[ki + 1])
        ang = np.degrees(np.angle(loops.at(pi_, np.exp(1j * wc * dt))))
        pmj = np.remainder(ang, 360.0) - 180.0
        for j in range(pi_.size):
            q = pi_[j]
            if abs(pmj[j]) < abs(pm[q]):
                pm[q], w_pm[q] = pmj[j], wc[j]
    return BatchMargins(upper, lower, pm, w_up, w_lo, w_pm)


def loop_margins(loop: control.StateSpace, channel: str, n_grid: int = 4000) -> Margins:
    """Margins of one discrete loop L by ``control.stability_margins``, and its gain margins split by
    direction.

    The 400 Hz poles sit close to z = 1, where python-control's polynomial ("poly") method for
    discrete systems loses accuracy (it returns inconsistent margins here), so the frequency
    response is computed on a dense log grid up to Nyquist (batched solves) and handed to
    ``control.stability_margins`` as (mag, phase, omega) data, its frequency-response method.  Its
    brackets cannot see a phase crossover exactly at the Nyquist frequency, where L is real; that
    crossing (L(-1) < 0) is added from L(-1) directly."""
    import control

    w = frequency_grid(loop.dt, n_grid, nyquist=False)
    a, b, c = loop.A[None], loop.B[:, 0][None], -loop.C[0][None]
    resp = batch_frequency_response(a, b, c, np.exp(1j * w * loop.dt))[0]
    gms, pms, sms, wpcs, wgcs, _ = control.stability_margins(
        (np.abs(resp), np.degrees(np.angle(resp)), w), returnall=True)
    gms, wpcs = list(np.atleast_1d(gms)), list(np.atleast_1d(wpcs))
    l_nyq = float(pointwise_frequency_response(a, b, c, -np.ones(1)).real[0])
    if l_nyq < 0:
        gms.append(1.0 / abs(l_nyq))
        wpcs.append(math.pi / loop.dt)
    gms_db = [20 * math.log10(g) if g > 0 else -math.inf for g in gms]
    up = [(g, w_) for g, w_ in zip(gms_db, wpcs, strict=True) if g >= 0]
    lo = [(-g, w_) for g, w_ in zip(gms_db, wpcs, strict=True) if g < 0]
    upper, w_up = min(up) if up else (math.inf, math.nan)
    lower, w_lo = min(lo) if lo else (math.inf, math.nan)
    pms = np.atleast_1d(pms)
    wgcs = np.atleast_1d(wgcs)
    if pms.size:
        j = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[j]), float(wgcs[j])
    else:
        pm, wgc = math.inf, math.nan
    sms = np.atleast_1d(sms)
    sm = float(np.min(sms)) if sms.size else float(np.min(np.abs(1 + resp)))
    return Margins(channel, float(upper), float(lower), float(min(upper, lower)), pm, float(w_up), float(w_lo), wgc, sm)


def all_loop_margins(trim: TrimPoint, params: Params, gains: np.ndarray | None = None) -> dict[str, Margins]:
    """Margins of the roll, pitch, yaw and collective-thrust loops broken at the plant input."""
    return {ch: loop_margins(loop_transfer(trim, params, ch, gains), ch) for ch in CHANNELS}
