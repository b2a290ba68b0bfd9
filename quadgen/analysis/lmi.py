"""A common quadratic Lyapunov function over a polytope of discrete closed loops, as an LMI (cvxpy).

Given vertex matrices A_1..A_V (the closed loop linearised at the 32 corners of the agent's gain box,
:mod:`quadgen.analysis.certify`), the certificate is a symmetric P with

    P > 0,    A_v^T P A_v - P < 0    for every vertex v,

a linear matrix inequality in P, solved here as a semidefinite programme with cvxpy and its interior-point
solver Clarabel (a solver failure counts as no certificate; SCS, the other bundled SDP solver, takes
minutes on these problems and returned unverifiable answers).  Then V(xi) = xi^T P xi decreases along xi_{k+1} = A xi_k
for every A in the convex hull conv{A_v}, and also when A switches inside the hull at every step
(quadratic stability).  It covers the whole gain box when A(k) is multi-affine in the gains (then
A(k) is the multilinear interpolation of the vertex matrices, a convex combination): the caller
checks that on its grid.

Numerics.  The loops have spectral radii around 0.998 (400 Hz), so the decrease is small and the states'
scales differ by orders of magnitude.  Decoupled blocks (connected components of the union of the
vertices' sparsity patterns, e.g. x/pitch, y/roll, z and yaw at hover) are solved separately: a
block-diagonal P loses nothing, since the compression of a common Lyapunov function to an invariant
block is one for that block.  Each block is put in the coordinates where the nominal loop's own
Lyapunov function (A_0^T P_0 A_0 - P_0 = -I) is the identity, then the SDP

    minimise t  subject to  I <= P <= t I,   A_v^T P A_v - P <= -mu I  (each v)

with mu = 1e-6 (a strict margin the solver's tolerances cannot fake).  The solver's answer is not
trusted: P is verified in numpy (double precision) by the generalised eigenvalues of (A_v^T P A_v, P),
whose largest is the guaranteed per-step decay rho^2 (V(xi_{k+1}) <= rho^2 V(xi_k)); only a verified
rho < 1 certifies.

When the LMI is infeasible, :func:`switching_growth` looks for a proof that no common quadratic
Lyapunov function can exist: a periodic switching between two vertices (m steps at one, n at the
other) whose product A_j^n A_i^m has spectral radius above 1 diverges, which a quadratic Lyapunov
function would forbid.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field

import numpy as np

#: Strict margin of the LMI in the scaled coordinates.
LMI_MARGIN = 1e-6
#: A verified decay rate below this certifies (rho < 1 with room for rounding).
RHO_CERTIFIED = 1.0 - 1e-9
#: Dwell times (controller steps) tried by the switching search.
DWELLS: tuple[int, ...] = (1, 2, 5, 10, 20, 50, 100)


@dataclass(frozen=True)
class BlockResult:
    """LMI result of one decoupled block of states."""

    states: tuple[int, ...]
    status: str                 # solver status, or "verified" / "not verified"
    rho: float | None           # verified decay per step (None without a P)
    condition: float | None     # cond(P) in the original coordinates


@dataclass(frozen=True)
class LyapunovResult:
    """A common quadratic Lyapunov function over the vertices, or why there is none."""

    certified: bool
    rho: float | None                    # max verified decay per step over the blocks
    blocks: tuple[BlockResult, ...]
    P: np.ndarray | None = field(repr=False)   # block-diagonal, original coordinates
    solver: str = ""


def decoupled_blocks(vertices: np.ndarray, tol: float = 1e-13) -> list[np.ndarray]:
    """Index sets of the states that no vertex matrix couples (connected components of the union of
    the sparsity patterns, entries below ``tol`` times the largest counting as zero)."""
    from scipy.sparse.csgraph import connected_components

    mag = np.max(np.abs(vertices), axis=0)
    pattern = mag > tol * max(1.0, float(np.max(mag)))
    n_comp, labels = connected_components(pattern | pattern.T, directed=False)
    return [np.nonzero(labels == c)[0] for c in range(n_comp)]


def verify(vertices: np.ndarray, p: np.ndarray) -> float:
    """The decay rho of V = xi^T P xi over the vertices: sqrt(max_v lambda_max(A_v^T P A_v, P)), inf
    when P is not positive definite."""
    import scipy.linalg as sla

    p = 0.5 * (p + p.T)
    if not np.all(np.isfinite(p)) or np.linalg.eigvalsh(p)[0] <= 0:
        return math.inf
    worst = 0.0
    for a in vertices:
        lam = sla.eigh(a.T @ p @ a, p, eigvals_only=True)
        worst = max(worst, float(lam[-1]))
    return math.sqrt(max(worst, 0.0))


def _scaling(nominal: np.ndarray) -> np.ndarray | None:
    """T with T^T T = P_0, the nominal loop's Lyapunov matrix (A_0^T P_0 A_0 - P_0 = -I); None when
    the nominal loop is not stable."""
    import scipy.linalg as sla

    if np.max(np.abs(np.linalg.eigvals(nominal))) >= 1.0:
        return None
    p0 = sla.solve_discrete_lyapunov(nominal.T, np.eye(nominal.shape[0]))
    p0 = 0.5 * (p0 + p0.T)
    try:
        return np.linalg.cholesky(p0).T
    except np.linalg.LinAlgError:
        return None


def _solve_block(vt: np.ndarray) -> tuple[np.ndarray | None, str, str]:
    """The SDP of the module docstring in scaled coordinates: (P or None, status, solver)."""
    import cvxpy as cp

    n = vt.shape[1]
    eye = np.eye(n)
    p = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    cons = [p >> eye, p << t * eye]
    for a in vt:
        m = a.T @ p @ a - p
        cons.append(0.5 * (m + m.T) << -LMI_MARGIN * eye)
    prob = cp.Problem(cp.Minimize(t), cons)
    status, used = "not solved", "CLARABEL"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver=used)
    except cp.error.SolverError as exc:
        return None, f"solver failed: {str(exc).splitlines()[0]}", used
    status = str(prob.status)
    if p.value is not None and status in ("optimal", "optimal_inaccurate"):
        return np.asarray(p.value), status, used
    return None, status, used


def common_lyapunov(vertices: np.ndarray, nominal: np.ndarray) -> LyapunovResult:
    """Search a common quadratic Lyapunov function for ``vertices`` (V, n, n); ``nominal`` (n, n), a
    stable member of the family, sets the coordinates.  Certified only when every block's P verifies
    with rho < 1 in numpy."""
    vertices = np.asarray(vertices, dtype=float)
    nominal = np.asarray(nominal, dtype=float)
    n = nominal.shape[0]
    p_full = np.zeros((n, n))
    blocks: list[BlockResult] = []
    rho_all = 0.0
    ok_all = True
    solver = ""
    for idx in decoupled_blocks(np.concatenate([vertices, nominal[None]])):
        v_b = vertices[:, idx][:, :, idx]
        t = _scaling(nominal[np.ix_(idx, idx)])
        if t is None:
            blocks.append(BlockResult(tuple(int(i) for i in idx), "nominal loop unstable", None, None))
            ok_all = False
            continue
        t_inv = np.linalg.inv(t)
        p_s, status, solver = _solve_block(t @ v_b @ t_inv)
        if p_s is None:
            blocks.append(BlockResult(tuple(int(i) for i in idx), status, None, None))
            ok_all = False
            continue
        p_b = t.T @ (0.5 * (p_s + p_s.T)) @ t
        rho = verify(v_b, p_b)
        good = rho < RHO_CERTIFIED
        blocks.append(BlockResult(tuple(int(i) for i in idx), ("verified" if good else "not verified") + f" ({status})",
                                  rho if math.isfinite(rho) else None, float(np.linalg.cond(p_b))))
        ok_all &= good
        rho_all = max(rho_all, rho)
        p_full[np.ix_(idx, idx)] = p_b
    return LyapunovResult(bool(ok_all), rho_all if ok_all else None, tuple(blocks), p_full if ok_all else None,
                          solver)


@dataclass(frozen=True)
class SwitchingGrowth:
    """The fastest-growing periodic switching found between two vertices."""

    growth: float        # spectral radius of A_j^n A_i^m to the power 1/(m + n), per step
    vertex_a: int
    steps_a: int
    vertex_b: int
    steps_b: int

    @property
    def diverges(self) -> bool:
        """Growth above 1: the switched linear loop diverges, so no common quadratic Lyapunov function."""
        return self.growth > 1.0


def switching_growth(vertices: np.ndarray, dwells: tuple[int, ...] = DWELLS, min_dwell: int = 1) -> SwitchingGrowth:
    """Largest per-step growth of the periodic switching "m steps at vertex i, n steps at vertex j"
    over all vertex pairs and dwell times m, n in ``dwells`` (at least ``min_dwell``)."""
    vertices = np.asarray(vertices, dtype=float)
    nv = vertices.shape[0]
    ds = [d for d in dwells if d >= min_dwell]
    if not ds:
        raise ValueError(f"no dwell time of at least {min_dwell} steps among {dwells}")
    powers = {d: np.stack([np.linalg.matrix_power(a, d) for a in vertices]) for d in ds}
    best = SwitchingGrowth(0.0, 0, ds[0], 0, ds[0])
    pairs = np.array(list(itertools.combinations(range(nv), 2)))
    for m, n in itertools.product(ds, ds):
        prod = powers[n][pairs[:, 1]] @ powers[m][pairs[:, 0]]
        g = np.max(np.abs(np.linalg.eigvals(prod)), axis=1) ** (1.0 / (m + n))
        k = int(np.argmax(g))
        if g[k] > best.growth:
            best = SwitchingGrowth(float(g[k]), int(pairs[k, 0]), m, int(pairs[k, 1]), n)
    return best


def multilinear_weights(actions: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Weights (N, V) of the multilinear interpolation on the box [-1, 1]^d of points ``actions`` (N, d)
    from its corners ``vertices`` (V, d): nonnegative, summing to one (a convex combination)."""
    t = 0.5 * (np.asarray(actions, dtype=float) + 1.0)
    w = np.ones((t.shape[0], vertices.shape[0]))
    for j, v in enumerate(vertices):
        w[:, j] = np.prod(np.where(v[None, :] > 0, t, 1.0 - t), axis=1)
    return w
