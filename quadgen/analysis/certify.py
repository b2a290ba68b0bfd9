"""Sampled stability check and robust-control certificate over the agent's action box, at every trim point.

The agent chooses n in [-1, 1]^5 and the gain law eq (22) sets k = k0 (1 + a n) on the five tuned
gains (a = 0.4).  For each trim point (hover, forward, banked; :mod:`quadgen.analysis.trim`), with an
optional first-order motor time constant tau in the closed loop, two different claims are made:

**The sampled check** evaluates, at the 32 vertices of the box and on a K^5 grid (default K = 5, so
32 + 3125 gain vectors), each gain vector held fixed:

- the trim, re-solved for every gain vector (the turn's yaw lag depends on k_P1,psi): batched Newton
  from the nominal trim;
- the moving-frame discrete closed-loop matrix A (16 x 16, 20 x 20 with motor states) and its
  eigenvalues: the spectral radius (stable iff < 1) and the damping ratio of every mode (zeta = -Re s
  / |s|, s = log(z) / dt);
- the loop margins at the plant input (roll, pitch, yaw torque and collective thrust channels, see
  :mod:`quadgen.analysis.linearize`) on the same K^5 grid by default (a coarser margin grid is an
  option: the smallest margins are not always at a vertex, e.g. the turn's phase margin is 0.01 deg
  lower at an interior point of the 5^5 grid than anywhere on the 3^5 grid);
- by bisection on a, the largest a in [0, 0.999] for which the whole box (vertices + grid) is stable,
  searching up from the configured a when the box is stable there and down otherwise (tolerance
  1e-3; the bisection assumes the stable a form an interval [0, a_max), and every a it reports was
  itself evaluated stable);
- the largest motor time constant with every sampled point stable (doubling from 50 ms, then
  bisection to 0.5 ms).

It is a check at those points: it says nothing about gains between them or gains that change.

**The certificate** (:mod:`quadgen.analysis.certify_lmi`): a common quadratic Lyapunov function for
the 32 vertex matrices, an LMI solved with cvxpy and verified in numpy.  Since A is multi-affine in
the gains (checked on the grid), it proves the linearised loop stable for every gain vector of the
box, even when the gains change at every step; when none exists it says why and up to which a one
does.

Speed.  A = G^-1 [[P_x E + P_T K_s,m], [K_s,ctrl], [K_s,m]] (linearize.JacobianFunctions): the plant
jacobians (P_x, P_T: RK4 over dt, the costly part) depend only on the trim's plant state and
thrusts, which the trim pins and which therefore do not depend on the gains (checked at every point
to 1e-9; points that differ get their own plant jacobians).  The jacobians of what the controller and
the motor lag hand on (K) come from ONE CasADi function mapped over all gain vectors
(``Function.map``, evaluated on numpy buffers); the eigenvalues of all 3157 matrices from one batched
``numpy.linalg.eigvals``.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from quadgen.analysis.action_box import N_VERTICES, action_points
from quadgen.analysis.certify_lmi import lyapunov_certificate
from quadgen.analysis.linearize import CHANNELS, channel_vector, discrete_to_continuous, jacobian_functions, modes
from quadgen.analysis.margins import BatchMargins, ClosedLoopModalLoops, batch_margins
from quadgen.analysis.trim import (
    N_CL,
    TRIM_NAMES,
    TrimError,
    check_motor_tau,
    frame_linear_part,
    lag_factor,
    trim_jacobian,
    trim_point,
    trim_residual,
    trim_spec,
)
from quadgen.model import layout
from quadgen.model.functions import build
from quadgen.model.params import Params

#: Largest a searched (a < 1 keeps every gain positive).
A_CAP = 0.999
#: Bisection tolerance on a.
A_TOL = 1e-3
#: Trim residual above which a gain vector counts as failed (no equilibrium reached).
TRIM_TOL = 1e-9
#: Trim residual below which the batched Newton iteration stops.
TRIM_CONVERGED = 1e-12
#: Motor time constants of the box search: the first tried, the cap, the bisection tolerance (s).
TAU_BOX_START = 0.05
TAU_CAP = 1.0
TAU_BOX_TOL = 5e-4
#: Deviation of a point's trim plant state / thrusts from the nominal's above which its plant
#: jacobians are evaluated at the point itself.
PLANT_SAME = 1e-9

_N_X = layout.N_STATE
_N_M = layout.N_MOTORS


@lru_cache(maxsize=4)
def _gains_from_action(params: Params) -> ca.Function:
    return build(params)["gains_from_action"]


def gains_for_actions(params: Params, actions: np.ndarray, a: float) -> np.ndarray:
    """Full gain vectors (N, 10) of eq (22) through the registry's ``gains_from_action`` (mapped)."""
    n = actions.shape[0]
    full, _ = _gains_from_action(params).map(n)(params.gains.to_vector(), actions.T, a)
    return np.asarray(full, dtype=float).T


class BufferedMap:
    """``fn.map(n)`` evaluated on numpy buffers: inputs (n, k) arrays, outputs (n, rows, cols).

    Avoids the DM conversions of a plain call (they cost as much as the evaluation here).  Every input
    and output of ``fn`` must be dense."""

    def __init__(self, fn: ca.Function, n: int, threads: int = 1) -> None:
        self.n = n
        mapped = fn.map(n, "thread", threads) if threads > 1 else fn.map(n, "serial")
        self._fn = mapped
        self._buf, self._eval = mapped.buffer()
        self._in = [np.zeros(fn.nnz_in(i) * n) for i in range(fn.n_in())]
        self._out = [np.zeros(fn.nnz_out(i) * n) for i in range(fn.n_out())]
        self._shape = [(fn.size1_out(i), fn.size2_out(i)) for i in range(fn.n_out())]
        for i in range(fn.n_in()):
            if fn.nnz_in(i) != fn.numel_in(i):
                raise ValueError(f"{fn.name()}: input {i} is not dense")
            self._buf.set_arg(i, memoryview(self._in[i]))
        for i in range(fn.n_out()):
            if fn.nnz_out(i) != fn.numel_out(i):
                raise ValueError(f"{fn.name()}: output {i} is not dense")
            self._buf.set_res(i, memoryview(self._out[i]))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for buf, arg in zip(self._in, args, strict=True):
            arr = np.asarray(arg, dtype=float)
            buf[:] = np.broadcast_to(arr, (self.n,) + arr.shape[-1:]).reshape(-1) if arr.ndim < 2 else arr.reshape(-1)
        self._eval()
        if self._buf.ret() != 0:
            raise RuntimeError(f"{self._fn.name()}: evaluation failed")
        return [o.reshape(self.n, cols, rows).transpose(0, 2, 1).copy() for o, (rows, cols) in
                zip(self._out, self._shape, strict=True)]


@dataclass
class BoxEvaluation:
    """Per-gain-vector results of one trim point at one a."""

    actions: np.ndarray         # (N, 5)
    gains: np.ndarray           # (N, 10)
    rho: np.ndarray             # (N,) spectral radius (inf where the trim failed)
    zeta_min: np.ndarray        # (N,) smallest damping ratio of the point's modes
    wn_at_zeta_min: np.ndarray  # (N,) natural frequency of that mode (rad/s)
    trim_ok: np.ndarray         # (N,) bool
    w: np.ndarray = field(repr=False)  # (N, 20) trims (s, r)

    @property
    def stable(self) -> np.ndarray:
        """Asymptotically stable (spectral radius < 1) and trimmed."""
        return self.trim_ok & (self.rho < 1.0)


class BoxEvaluator:
    """Batched evaluation of one trim point over gain vectors: trims, A, eigenvalues, margins.

    ``motor_tau_s`` (s): the motor time constant of the closed loop (0 = no lag, 16 states; > 0: the
    motor thrusts are states, 20); :meth:`set_motor_tau_s` changes it (to another value > 0 when the
    evaluator was built with one) without rebuilding the mapped functions."""

    def __init__(self, params: Params, name: str, threads: int | None = None, d: np.ndarray | None = None,
                 motor_tau_s: float = 0.0) -> None:
        self.params = params
        self.name = name
        self.d = d
        self.spec = trim_spec(name, params)
        self.motors = check_motor_tau(motor_tau_s) > 0.0
        self.fns = jacobian_functions(params, d, self.motors)
        self.model = self.fns.model
        self.n_s = self.model.n_s
        self.threads = max(1, min(4, os.cpu_count() or 1)) if threads is None else max(1, threads)
        self.g_inv = frame_linear_part(-self.spec.rotation, self.n_s)
        self._maps: dict[tuple[str, int], BufferedMap] = {}
        self.set_motor_tau_s(motor_tau_s)

    def set_motor_tau_s(self, motor_tau_s: float) -> None:
        """Re-solve the nominal trim (raises TrimError when unreachable) and its plant jacobians for a
        motor time constant (> 0 exactly when the evaluator has motor states)."""
        tau = check_motor_tau(motor_tau_s)
        if (tau > 0.0) != self.motors:
            raise ValueError(f"this evaluator was built {'with' if self.motors else 'without'} motor states; "
                             f"motor_tau_s = {tau:g} needs {'none' if self.motors else 'them'}")
        self.motor_tau_s = tau
        self.lag = lag_factor(self.params, tau)
        self.nominal = trim_point(self.name, self.params, d=self.d, motor_tau_s=tau)
        self.w0 = np.concatenate([self.nominal.s, self.nominal.ref])
        p_x, p_t, _ = (np.asarray(v) for v in self.fns.plant_step(self.nominal.x, self.nominal.thrusts))
        self.p_x, self.p_t = p_x, p_t

    def _map(self, which: str, n: int) -> BufferedMap:
        key = (which, n)
        if key not in self._maps:
            fn = {"ctrl": self.fns.ctrl, "plant_step": self.fns.plant_step, "loop_bc": self.fns.loop_bc}[which]
            self._maps[key] = BufferedMap(fn, n, self.threads)
        return self._maps[key]

    def assemble(self, k_s: np.ndarray, k_r: np.ndarray, p_x: np.ndarray | None = None,
                 p_t: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Moving-frame (A, B) (N, n_s, n_s), (N, n_s, N_REF) from the jacobians K_s (N, 8, n_s), K_r
        (N, 8, N_REF) of u = (motors_next, ctrl_next) and the plant jacobians (default: at the nominal
        trim): x rows P_x E + P_T K_m, filter rows K_ctrl, motor rows K_m."""
        p_x = self.p_x if p_x is None else p_x
        p_t = self.p_t if p_t is None else p_t
        n, n_s = k_s.shape[0], self.n_s
        js = np.empty((n, n_s, n_s))
        js[:, :_N_X, :] = p_t @ k_s[:, :_N_M, :]
        js[:, :_N_X, :_N_X] += p_x
        js[:, _N_X:N_CL, :] = k_s[:, _N_M:, :]
        jr = np.empty((n, n_s, layout.N_REF))
        jr[:, :_N_X, :] = p_t @ k_r[:, :_N_M, :]
        jr[:, _N_X:N_CL, :] = k_r[:, _N_M:, :]
        if self.motors:
            js[:, N_CL:, :] = k_s[:, :_N_M, :]
            jr[:, N_CL:, :] = k_r[:, :_N_M, :]
        return self.g_inv @ js, self.g_inv @ jr

    def solve(self, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Trims w (N, n_s + N_REF), their closed-loop A (N, n_s, n_s) and a bool (N,) of those reached
        (converged, motors inside (0, Tmax), attitude reference inside the tilt limit, finite A).

        Newton on the stacked residual of trim.py, every gain vector at once, warm-started at the
        nominal trim (already the solution where the trim does not depend on the tuned gains)."""
        n, n_s = gains.shape[0], self.n_s
        w = np.tile(self.w0, (n, 1))
        ctrl, plant = self._map("ctrl", n), self._map("plant_step", n)
        res = np.full(n, np.inf)
        for _ in range(12):
            k_s, k_r, u = ctrl(w[:, :n_s], w[:, n_s:], gains, self.lag)
            u = u[:, :, 0]
            _, _, x_next = plant(w[:, :_N_X], u[:, :_N_M])
            f = np.hstack([x_next[:, :, 0], u[:, _N_M:]] + ([u[:, :_N_M]] if self.motors else []))
            r = trim_residual(w[:, :n_s], w[:, n_s:], f, gains, self.spec)
            res = np.max(np.abs(r), axis=1)
            todo = res > TRIM_CONVERGED
            if not np.any(todo) or not np.all(np.isfinite(res)):
                break
            a_t, b_t = self.assemble(k_s[todo], k_r[todo])
            jac = trim_jacobian(a_t, b_t, self.spec)
            try:
                w[todo] = w[todo] - np.linalg.solve(jac, r[todo][:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                res[todo] = np.inf
                break
        thrusts = u[:, :_N_M]
        a_mat, _ = self.assemble(k_s, k_r)
        # Points whose trim plant state or thrusts moved from the nominal: their own plant jacobians.
        dev = np.maximum(np.max(np.abs(w[:, :_N_X] - self.nominal.x), axis=1),
                         np.max(np.abs(thrusts - self.nominal.thrusts), axis=1))
        moved = np.nonzero(dev > PLANT_SAME)[0]
        if moved.size:
            p_x, p_t, _ = plant(w[:, :_N_X], thrusts)
            a_mat[moved], _ = self.assemble(k_s[moved], k_r[moved], p_x[moved], p_t[moved])
        ok = np.isfinite(res) & (res < TRIM_TOL)
        tmax = self.params.vehicle.Tmax
        ok &= np.all((thrusts > 0) & (thrusts < tmax), axis=1)
        # roll and pitch inside the tilt limit (at the trim the attitude equals its reference)
        tilt = math.radians(self.params.controller.tilt_max_deg)
        ok &= np.max(np.abs(w[:, [layout.STATE.index("phi"), layout.STATE.index("theta")]]), axis=1) < tilt
        ok &= np.all(np.isfinite(a_mat), axis=(1, 2))
        return w, a_mat, ok

    def evaluate(self, actions: np.ndarray, a: float) -> BoxEvaluation:
        """Trims, spectral radius and damping at every action for gain-law range a."""
        gains = gains_for_actions(self.params, actions, a)
        w, amat, ok = self.solve(gains)
        amat[~ok] = 0.0
        eig = np.linalg.eigvals(amat)
        rho = np.max(np.abs(eig), axis=1)
        rho[~ok] = np.inf
        _, wn, zeta = discrete_to_continuous(eig, self.nominal.dt)
        zeta = np.where(np.isfinite(zeta), zeta, 1.0)
        j = np.argmin(zeta, axis=1)
        rows = np.arange(len(j))
        return BoxEvaluation(actions, gains, rho, zeta[rows, j], wn[rows, j], ok, w)

    def matrices(self, actions: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray]:
        """Closed-loop A (N, n_s, n_s) at ``actions`` and whether each trim was reached (N,)."""
        _, a_mat, ok = self.solve(gains_for_actions(self.params, actions, a))
        return a_mat, ok

    def mode_label(self, gains: np.ndarray, which: str) -> str | None:
        """Dominant state (largest participation) of the slowest mode (``which`` = "rho") or the least
        damped one ("zeta") at one gain vector."""
        w, a_mat, ok = self.solve(np.asarray(gains, dtype=float)[None, :])
        if not ok[0]:
            return None
        ms = modes(a_mat[0], self.nominal.dt)
        if which == "rho":
            return ms[0].state
        return min(ms, key=lambda m: m.zeta if math.isfinite(m.zeta) else 1.0).state

    def box_stable(self, actions: np.ndarray, a: float) -> bool:
        """Whether every action point is stable at a: the 32 vertices first (a cheap early exit), then all."""
        if not np.all(self.evaluate(actions[:N_VERTICES], a).stable):
            return False
        return bool(np.all(self.evaluate(actions, a).stable))

    def margins(self, actions: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray, BatchMargins]:
        """Batched loop margins at ``actions`` for all channels (CHANNELS): (gains, trimmed, BatchMargins
        over N * len(CHANNELS) loops ordered point-major, channel-minor).  The cut's input and output
        maps come from one mapped CasADi call; the loops' responses from the closed loop's modal form."""
        gains = gains_for_actions(self.params, actions, a)
        w, a_cl, ok = self.solve(gains)
        n, n_s = gains.shape[0], self.n_s
        nch = len(CHANNELS)
        reps = np.repeat(np.arange(n), nch)
        e = np.tile(np.array([channel_vector(ch) for ch in CHANNELS]), (n, 1))
        b_o, c_o = self._map("loop_bc", n * nch)(
            w[reps, :n_s], w[reps, n_s:], gains[reps], np.full((n * nch, 1), self.spec.rotation),
            np.full((n * nch, 1), self.lag), e)
        b_o = b_o[:, :, 0].reshape(n, nch, n_s)
        c_o = c_o[:, 0, :].reshape(n, nch, n_s)
        a_cl = np.where(ok[:, None, None], a_cl, 0.0)
        return gains, ok, batch_margins(ClosedLoopModalLoops(a_cl, b_o, c_o), self.nominal.dt)


def _gains_dict(gains: np.ndarray) -> dict[str, float]:
    return {layout.GAINS[i]: float(gains[i]) for i in layout.TUNED_INDEX}


def _where(actions: np.ndarray, gains: np.ndarray, i: int, **extra: object) -> dict:
    out: dict = {"action": [float(v) for v in actions[i]], "gains": _gains_dict(gains[i])}
    out.update(extra)
    return out


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


@dataclass(frozen=True)
class SafeA:
    """Result of the bisection on a."""

    a: float            # largest a evaluated stable (0.0 when even the manual gains are not)
    a_unstable: float   # smallest a evaluated unstable above it (nan when capped)
    capped: bool        # stable up to A_CAP: every a < 1 searched
    evaluations: int


def max_safe_a(evaluator: BoxEvaluator, actions: np.ndarray, a0: float, tol: float = A_TOL,
               a_cap: float = A_CAP) -> SafeA:
    """Largest a (to ``tol``) with every action point stable, by bisection from a0."""
    count = 1
    if evaluator.box_stable(actions, a0):
        lo, hi = a0, a_cap
        count += 1
        if evaluator.box_stable(actions, hi):
            return SafeA(a_cap, math.nan, True, count)
    else:
        lo, hi = 0.0, a0
        count += 1
        if not evaluator.box_stable(actions, 0.0):
            return SafeA(0.0, 0.0, False, count)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        count += 1
        if evaluator.box_stable(actions, mid):
            lo = mid
        else:
            hi = mid
    return SafeA(lo, hi, False, count)


@dataclass(frozen=True)
class SafeTau:
    """Result of the search for the largest motor time constant with the whole box stable."""

    tau: float              # largest tau evaluated with every point stable (s)
    tau_unstable: float     # smallest tau evaluated unstable above it (nan when capped)
    capped: bool            # stable up to TAU_CAP
    limited_by: dict | None  # the first unstable point there
    evaluations: int


def max_safe_tau(params: Params, name: str, actions: np.ndarray, a: float, d: np.ndarray | None = None,
                 tol: float = TAU_BOX_TOL, cap: float = TAU_CAP) -> SafeTau:
    """Largest motor time constant (to ``tol``) with every action point stable at gain-law range a:
    doubling from TAU_BOX_START until a point is unstable (or the trim is lost), then bisection.
    Assumes tau = 0 stable (the caller's sampled check)."""
    ev = BoxEvaluator(params, name, d=d, motor_tau_s=TAU_BOX_START)
    count = 0

    def stable(tau: float) -> bool:
        nonlocal count
        count += 1
        try:
            ev.set_motor_tau_s(tau)
        except TrimError:
            return False
        return ev.box_stable(actions, a)

    lo, hi = 0.0, TAU_BOX_START
    while stable(hi):
        lo = hi
        if hi >= cap:
            return SafeTau(lo, math.nan, True, None, count)
        hi = min(cap, 2.0 * hi)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    limited: dict | None = None
    try:
        ev.set_motor_tau_s(hi)
        over = ev.evaluate(actions, a)
        j = int(np.argmax(over.rho))
        limited = _where(actions, over.gains, j, motor_tau_s=hi, spectral_radius=_finite(float(over.rho[j])),
                         mode_state=ev.mode_label(over.gains[j], "rho"))
    except TrimError as exc:
        limited = {"motor_tau_s": hi, "trim": str(exc)}
    return SafeTau(lo, hi, False, limited, count)


def certify_point(params: Params, name: str, grid: int = 5, a: float | None = None,
                  margin_grid: int | None = None, bisect: bool = True, d: np.ndarray | None = None,
                  motor_tau_s: float = 0.0, lmi: bool = True, tau_search: bool = True) -> dict:
    """Sampled check and certificate of one trim point (see module docstring) as a JSON-ready dict.

    Sampled check (eigenvalues and margins at 32 vertices + the grid, each gain vector held fixed):
    ``worst_spectral_radius``, ``min_damping``, ``min_gain_margin_db`` (the smaller of the upper and
    lower gain margins, dB), ``min_phase_margin_deg``, ``max_safe_a``, each with a ``..._at`` entry
    saying where (action, tuned gains, channel, frequency, dominant state of the mode, and ``ties``: how
    many other gain vectors reach the same value within 1e-12, e.g. those differing only in the yaw
    gains), ``stable``/``verdict`` (of the sampled check), ``max_safe_motor_tau_s`` (the largest motor
    time constant with every sampled point stable).  Certificate (``lmi``): ``lyapunov``, see
    :func:`quadgen.analysis.certify_lmi.lyapunov_certificate`.  ``d`` is the plant disturbance input
    of the trims (default none: the nominal model); ``motor_tau_s`` the motor time constant (s) of the
    closed loop."""
    t0 = time.perf_counter()
    a = params.agent.gain_law_a if a is None else float(a)
    if not 0.0 <= a < 1.0:
        raise ValueError(f"the gain-law range a must be in [0, 1), got {a!r}")
    tau = check_motor_tau(motor_tau_s)
    ev = BoxEvaluator(params, name, d=d, motor_tau_s=tau)
    actions = action_points(grid)
    box = ev.evaluate(actions, a)
    stable = bool(np.all(box.stable))
    n_bad = int(np.sum(~box.stable))
    i_rho = int(np.argmax(box.rho))
    i_zeta = int(np.argmin(box.zeta_min))
    kmg = grid if margin_grid is None else margin_grid
    m_actions = action_points(kmg)[N_VERTICES:]
    m_gains, m_ok, mar = ev.margins(m_actions, a)
    nch = len(CHANNELS)
    gm = np.where(m_ok[:, None], mar.gm_db.reshape(-1, nch), -np.inf)
    pm = np.where(m_ok[:, None], np.abs(mar.pm_deg).reshape(-1, nch), -np.inf)
    ig, jg = np.unravel_index(int(np.argmin(gm)), gm.shape)
    ip, jp = np.unravel_index(int(np.argmin(pm)), pm.shape)
    k_g, k_p = ig * nch + jg, ip * nch + jp
    direction = "increase" if mar.upper_db[k_g] <= mar.lower_db[k_g] else "decrease"
    w_g = mar.w_upper[k_g] if direction == "increase" else mar.w_lower[k_g]
    points = f"{len(actions)} gain vectors ({N_VERTICES} vertices + {grid}^5 grid)"
    lag = f", motor tau {tau:g} s" if tau > 0 else ""
    out: dict = {
        "stable": stable,
        "check": "sampled: eigenvalues of the linearised loop at each gain vector, held fixed",
        "verdict": (f"SAMPLED CHECK STABLE: all {points} at a = {a:g}{lag} (fixed gains; a check at these points, "
                    "not a proof between them)" if stable else
                    f"SAMPLED CHECK UNSTABLE: {n_bad} of the {points} at a = {a:g}{lag} are unstable or cannot "
                    "be trimmed"),
        "motor_tau_s": tau,
        "worst_spectral_radius": _finite(float(box.rho[i_rho])),
        "worst_spectral_radius_at": _where(actions, box.gains, i_rho,
                                           mode_state=ev.mode_label(box.gains[i_rho], "rho"),
                                           ties=int(np.sum(box.rho >= box.rho[i_rho] - 1e-12)) - 1),
        "min_damping": float(box.zeta_min[i_zeta]),
        "min_damping_at": _where(actions, box.gains, i_zeta, wn_rad_s=float(box.wn_at_zeta_min[i_zeta]),
                                 mode_state=ev.mode_label(box.gains[i_zeta], "zeta"),
                                 ties=int(np.sum(box.zeta_min <= box.zeta_min[i_zeta] + 1e-12)) - 1),
        "min_gain_margin_db": _finite(float(gm[ig, jg])),
        "min_gain_margin_at": _where(m_actions, m_gains, ig, channel=CHANNELS[jg], direction=direction,
                                     w_rad_s=_finite(float(w_g))),
        "min_upper_gain_margin_db": _finite(float(np.min(np.where(m_ok[:, None], mar.upper_db.reshape(-1, nch),
                                                                    -np.inf)))),
        "min_lower_gain_margin_db": _finite(float(np.min(np.where(m_ok[:, None], mar.lower_db.reshape(-1, nch),
                                                                    -np.inf)))),
        "min_phase_margin_deg": _finite(float(mar.pm_deg[k_p])) if m_ok[ip] else None,
        "min_phase_margin_at": _where(m_actions, m_gains, ip, channel=CHANNELS[jp],
                                      w_rad_s=_finite(float(mar.w_pm[k_p]))),
        "margin_channels": list(CHANNELS),
        "unstable_points": n_bad,
        "points": int(len(actions)),
        "margin_points": int(len(m_actions)),
        "grid": int(grid),
        "margin_grid": int(kmg),
        "a": a,
        "trim": ev.nominal.summary(),
    }
    if not stable:
        bad = np.nonzero(~box.stable)[0][:5]
        out["unstable_examples"] = [_where(actions, box.gains, int(i), spectral_radius=_finite(float(box.rho[i])),
                                           trimmed=bool(box.trim_ok[i])) for i in bad]
    if bisect:
        safe = max_safe_a(ev, actions, a)
        out["max_safe_a"] = safe.a
        out["max_safe_a_capped"] = safe.capped
        if safe.capped:
            note = f"the whole box is stable for every a searched, up to {A_CAP} (a < 1)"
        elif safe.a == 0.0:
            note = "even the manual gains (a = 0) are unstable"
        else:
            note = f"bisection to {A_TOL:g}: the box is stable at a = {safe.a:.4f} and not at a = {safe.a_unstable:.4f}"
        out["max_safe_a_note"] = note
        out["max_safe_a_unstable_at"] = _finite(safe.a_unstable)
        if math.isfinite(safe.a_unstable):
            over = ev.evaluate(actions, safe.a_unstable)
            j = int(np.argmax(over.rho))
            out["max_safe_a_limited_by"] = _where(actions, over.gains, j, a=safe.a_unstable,
                                                  spectral_radius=_finite(float(over.rho[j])),
                                                  mode_state=ev.mode_label(over.gains[j], "rho"))
        out["bisection_evaluations"] = safe.evaluations
    if tau_search and stable:
        st = max_safe_tau(params, name, actions, a, d)
        out["max_safe_motor_tau_s"] = st.tau
        out["max_safe_motor_tau_capped"] = st.capped
        out["max_safe_motor_tau_unstable_at_s"] = _finite(st.tau_unstable)
        out["max_safe_motor_tau_limited_by"] = st.limited_by
        out["max_safe_motor_tau_note"] = (
            f"every sampled point is stable for every motor time constant searched, up to {TAU_CAP:g} s" if st.capped
            else f"bisection to {TAU_BOX_TOL * 1e3:g} ms: every sampled point is stable at tau = "
                 f"{st.tau * 1e3:.2f} ms, not at {st.tau_unstable * 1e3:.2f} ms")
        out["max_safe_motor_tau_evaluations"] = st.evaluations
    if lmi:
        agent_steps = max(1, int(round(params.agent.period_s / params.controller.dt)))
        out["lyapunov"] = lyapunov_certificate(ev, actions[:N_VERTICES], a, agent_steps)
    out["seconds"] = time.perf_counter() - t0
    return out


def certify(params: Params, grid: int = 5, a: float | None = None, margin_grid: int | None = None,
            trims: tuple[str, ...] = TRIM_NAMES, bisect: bool = True, d: np.ndarray | None = None,
            motor_tau_s: float = 0.0, lmi: bool = True, tau_search: bool = True) -> dict[str, dict]:
    """The sampled check and the certificate at every trim point: {"hover": {...}, "forward": {...},
    "banked": {...}}, with a motor time constant ``motor_tau_s`` (s) in the closed loop.

    Raises :class:`TrimError` when a trim point is unreachable with the manual gains (before any
    evaluation), ValueError for a bad grid, a or motor time constant."""
    action_points(grid)
    if margin_grid is not None:
        action_points(margin_grid)
    tau = check_motor_tau(motor_tau_s)
    for name in trims:
        trim_point(name, params, d=d, motor_tau_s=tau)      # fail fast on unreachable manoeuvres
    return {name: certify_point(params, name, grid, a, margin_grid, bisect, d, tau, lmi, tau_search)
            for name in trims}


__all__ = ["TrimError", "certify", "certify_point", "gains_for_actions", "max_safe_a",
           "max_safe_tau"]
