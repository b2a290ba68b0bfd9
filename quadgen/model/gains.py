"""Gain law, eq (22): k_new = k (1 + a n), n clipped to [-1, 1] (eq 25's final clip)."""

from __future__ import annotations

import casadi as ca


def gain_law(k0: ca.SX, n: ca.SX, a: ca.SX) -> ca.SX:
    """Eq (22) element-wise on the five tuned gains; a non-finite n counts as 0 (manual gain)."""
    n_safe = ca.if_else(ca.fabs(n) < 1e30, n, 0)
    return k0 * (1 + a * ca.fmin(ca.fmax(n_safe, -1), 1))
