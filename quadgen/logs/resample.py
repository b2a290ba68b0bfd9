"""Log signals onto a uniform time grid: sample-and-hold for setpoints, interpolation for measurements.

PX4 topics arrive at their own, uneven rates (an attitude at 50-250 Hz, a setpoint when it changes).
Metrics at the agent rate (eq 26, 20 Hz) and the identification need them on one grid.  Every
function marks a grid time NaN where the signal has no valid sample close enough: before the first
sample, after the last one (by more than the allowed age or gap), or inside a gap of the log.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadgen.sim.engine.attitude import unit_quaternions

__all__ = ["hold", "interp_linear", "interp_quaternions", "uniform_grid"]


def uniform_grid(t0: float, t1: float, dt: float) -> np.ndarray:
    """Times ``t0, t0 + dt, ...`` up to ``t1`` (inclusive within a millionth of a step)."""
    if not dt > 0:
        raise ValueError(f"grid step must be positive, got {dt!r}")
    n = int(np.floor((t1 - t0) / dt + 1e-6)) + 1
    return t0 + np.arange(max(n, 0)) * dt


def _prepare(t_src: Any, values: Any) -> tuple[np.ndarray, np.ndarray, bool]:
    t = np.asarray(t_src, dtype=float)
    v = np.asarray(values, dtype=float)
    flat = v.ndim == 1
    v2 = v[:, None] if flat else v
    if t.ndim != 1 or v2.shape[0] != t.size:
        raise ValueError(f"times {t.shape} and values {v.shape} do not match")
    order = np.argsort(t, kind="stable")
    return t[order], v2[order], flat


def hold(t_src: Any, values: Any, t_grid: Any, max_age: float | None = None) -> np.ndarray:
    """The last sample at or before each grid time (zero-order hold), NaN before the first sample
    and where the last sample is older than ``max_age`` seconds (a setpoint no longer published)."""
    t, v, flat = _prepare(t_src, values)
    tg = np.asarray(t_grid, dtype=float)
    out = np.full((tg.size, v.shape[1]), np.nan)
    if t.size:
        i = np.searchsorted(t, tg, side="right") - 1
        ok = i >= 0
        if max_age is not None:
            ok &= tg - t[np.clip(i, 0, None)] <= max_age
        out[ok] = v[i[ok]]
    return out[:, 0] if flat else out


def _gap_mask(t: np.ndarray, tg: np.ndarray, max_gap: float | None) -> np.ndarray:
    """Grid times inside [t[0], t[-1]] whose bracketing samples are at most ``max_gap`` apart."""
    ok = (tg >= t[0]) & (tg <= t[-1])
    if max_gap is not None and t.size > 1:
        j = np.clip(np.searchsorted(t, tg, side="right"), 1, t.size - 1)
        ok &= (t[j] - t[j - 1] <= max_gap) | (tg == t[j - 1]) | (tg == t[j])
    return ok


def interp_linear(t_src: Any, values: Any, t_grid: Any, max_gap: float | None = None) -> np.ndarray:
    """Linear interpolation of each column at the grid times; NaN outside the samples and inside gaps
    longer than ``max_gap`` (s).  A NaN sample makes its neighbourhood NaN (no value is invented)."""
    t, v, flat = _prepare(t_src, values)
    tg = np.asarray(t_grid, dtype=float)
    out = np.full((tg.size, v.shape[1]), np.nan)
    if t.size >= 2:
        ok = _gap_mask(t, tg, max_gap)
        for j in range(v.shape[1]):
            out[ok, j] = np.interp(tg[ok], t, v[:, j])
            bad = ~np.isfinite(v[:, j])
            if np.any(bad):  # np.interp spreads NaN only sometimes: mark every interval next to one
                k = np.clip(np.searchsorted(t, tg[ok], side="right"), 1, t.size - 1)
                near = bad[k] | bad[k - 1]
                col = out[ok, j]
                col[near] = np.nan
                out[ok, j] = col
    elif t.size == 1:
        hit = tg == t[0]
        out[hit] = v[0]
    return out[:, 0] if flat else out


def interp_quaternions(t_src: Any, q: Any, t_grid: Any, max_gap: float | None = None) -> np.ndarray:
    """Unit quaternions ``[w, x, y, z]`` at the grid times: each sample flipped onto the hemisphere
    of its predecessor (q and -q are the same attitude), interpolated linearly and renormalised
    (normalised linear interpolation, within 1e-4 rad of slerp between samples 10 degrees apart)."""
    t, qq, _ = _prepare(t_src, q)
    qq = unit_quaternions(qq)
    if qq.shape[0] > 1:
        dots = np.einsum("ij,ij->i", qq[1:], qq[:-1])
        flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
        qq = qq * flips[:, None]
    return unit_quaternions(interp_linear(t, qq, t_grid, max_gap))
