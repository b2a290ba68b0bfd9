"""The robust-control certificate of ``quadgen certify``: a common quadratic Lyapunov function over the
gain box, at one trim point.

The gain law eq (22), k = k0 (1 + a n), is affine in the action n, and the linearised closed loop
A(k) (:mod:`quadgen.analysis.certify`) is multi-affine in the five tuned gains: each gain enters the
inner loop of eq (13) at most linearly in every product (k_P2 k_P1, k_D k_P1), and the trim of hover
and forward flight does not depend on them.  A multi-affine A(n) on the box [-1, 1]^5 is the
multilinear interpolation of its 32 corner matrices, a convex combination, so every A(n) lies in
conv{A(vertices)}.  A common quadratic Lyapunov function for the 32 vertex matrices
(:func:`quadgen.analysis.lmi.common_lyapunov`) therefore proves the linearised loop stable for every
gain vector in the box, *and* when the agent changes the gains inside the box at every controller
step.  The multi-affinity is checked, not assumed: the deviation of A on the 3^5 grid from the
vertices' interpolation is reported (machine precision at hover and forward; about 1e-10 relative in
the turn, whose yaw lag, and so its trim, moves with k_P1,psi).

Without a certificate at the configured a, two facts are reported: the largest a (bisection, to
A_CERT_TOL) with one, and the fastest-growing periodic switching between two vertices
(:func:`quadgen.analysis.lmi.switching_growth`) at any dwell time and at dwell times no shorter than
the agent's period; growth above 1 proves that no common quadratic Lyapunov function exists.
"""

from __future__ import annotations

import math

import numpy as np

from quadgen.analysis.action_box import action_points
from quadgen.analysis.lmi import common_lyapunov, multilinear_weights, switching_growth
from quadgen.analysis.trim import N_CL
from quadgen.model import layout

#: Bisection tolerance of the largest certified a.
A_CERT_TOL = 0.01
#: Interior points of the multi-affinity check (3^5 grid).
CHECK_GRID = 3


#: Names of the motor states in the certificate's coordinates (thrust/torque, eq 5).
MOTOR_COORDINATES: tuple[str, ...] = ("motors_T_total", "motors_M_p", "motors_M_q", "motors_M_r")


def _motor_coordinates(ev) -> np.ndarray | None:
    """State transform putting the motor states in thrust/torque coordinates (the allocation of eq 5),
    which decouples the blocks at hover; None without motor states."""
    if not ev.motors:
        return None
    alloc = ev.model.registry["allocation"]
    m = np.column_stack([np.asarray(alloc(np.eye(layout.N_MOTORS)[:, i])).ravel() for i in range(layout.N_MOTORS)])
    s = np.eye(ev.n_s)
    s[N_CL:, N_CL:] = m
    return s


def _family(ev, vertex_actions: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(vertex matrices, nominal, vertex matrices in the certificate's coordinates, all trimmed)."""
    a_v, ok = ev.matrices(vertex_actions, a)
    a0, _ = ev.matrices(np.zeros((1, layout.N_TUNED)), a)
    s = _motor_coordinates(ev)
    if s is None:
        return a_v, a0[0], a_v, bool(np.all(ok))
    s_inv = np.linalg.inv(s)
    return a_v, s @ a0[0] @ s_inv, s @ a_v @ s_inv, bool(np.all(ok))


def _state_names(ev) -> tuple[str, ...]:
    return ev.model.states[:N_CL] + (MOTOR_COORDINATES if ev.motors else ())


def multiaffine_deviation(ev, vertex_actions: np.ndarray, a: float, grid: int = CHECK_GRID) -> float:
    """max |A(n) - sum_v w_v(n) A(v)| / max |A| over the interior points of a grid^5 grid (w: the
    multilinear interpolation weights)."""
    pts = action_points(grid)[len(vertex_actions):]
    a_g, ok_g = ev.matrices(pts, a)
    a_v, ok_v = ev.matrices(vertex_actions, a)
    if not (np.all(ok_g) and np.all(ok_v)):
        return math.inf
    interp = np.einsum("nv,vij->nij", multilinear_weights(pts, vertex_actions), a_v)
    return float(np.max(np.abs(interp - a_g)) / max(1e-300, float(np.max(np.abs(a_g)))))


def lyapunov_certificate(ev, vertex_actions: np.ndarray, a: float, agent_steps: int,
                         search_a: bool = True) -> dict:
    """The certificate at one trim point (``ev``: a certify.BoxEvaluator) for gain-law range a, as a
    JSON-ready dict: ``certified``, ``claim`` (what holds, in words), ``rho`` (verified per-step
    decrease factor of sqrt(V)), ``blocks``, ``multiaffine_deviation``, and without a certificate
    ``switching`` / ``switching_agent_dwell`` and ``max_certified_a``.

    The search for the largest certified a re-solves only the blocks that failed: the box of a
    smaller a lies inside the hull of the larger box's vertices (multi-affinity), so a block
    certified at a stays certified below it."""
    dev = multiaffine_deviation(ev, vertex_actions, a)
    a_v, a0_t, a_v_t, trimmed = _family(ev, vertex_actions, a)
    out: dict = {"method": "common quadratic Lyapunov function, LMI over the 32 vertex matrices (cvxpy)",
                 "a": a, "multiaffine_deviation": dev if math.isfinite(dev) else None}
    if not trimmed:
        out.update(certified=False, rho=None, blocks=[],
                   claim=f"NOT CERTIFIED at a = {a:g}: a vertex of the gain box cannot be trimmed")
        return out
    res = common_lyapunov(a_v_t, a0_t)
    names = _state_names(ev)
    out["solver"] = res.solver
    out["blocks"] = [{"states": [names[i] for i in b.states], "status": b.status, "rho": b.rho,
                      "condition_P": b.condition} for b in res.blocks]
    out["rho"] = res.rho
    hull_ok = math.isfinite(dev) and dev < 1e-8
    if res.certified:
        scope = ("every gain vector in the box, also when the gains change at every controller step"
                 if hull_ok else
                 f"every matrix in the hull of the vertex matrices (the grid deviates from it by {dev:.1e}, "
                 "so the box itself is covered only approximately)")
        out["certified"] = hull_ok
        out["claim"] = (f"{'CERTIFIED' if hull_ok else 'CERTIFIED FOR THE HULL'} at a = {a:g}: a common quadratic "
                        f"Lyapunov function V = xi^T P xi of the linearised loop at {ev.name} (motor tau "
                        f"{ev.motor_tau_s:g} s) decreases, sqrt(V) by at least a factor {res.rho:.9f} per step, for "
                        f"{scope}")
        return out
    out["certified"] = False
    grow = switching_growth(a_v)
    grow_agent = switching_growth(a_v, min_dwell=agent_steps)

    def _sw(g) -> dict:
        return {"growth_per_step": g.growth, "diverges": g.diverges,
                "action_a": vertex_actions[g.vertex_a].tolist(), "steps_a": g.steps_a,
                "action_b": vertex_actions[g.vertex_b].tolist(), "steps_b": g.steps_b}

    out["switching"] = _sw(grow)
    out["switching_agent_dwell"] = {**_sw(grow_agent), "min_steps": agent_steps}
    why = (f"none exists: switching between the vertex actions {vertex_actions[grow.vertex_a].tolist()} and "
           f"{vertex_actions[grow.vertex_b].tolist()} every {grow.steps_a} / {grow.steps_b} controller steps "
           f"diverges ({grow.growth:.6f} per step)" if grow.diverges else
           "the LMI is infeasible for the solver (no diverging switching found among the pairs tried)")
    agent = (f"; switching no faster than the agent (every {agent_steps} steps) "
             + ("also diverges" if grow_agent.diverges else f"grows at most {grow_agent.growth:.6f} per step"
                                                               " among the pairs tried (not a proof)"))
    claim = f"NOT CERTIFIED at a = {a:g}: no common quadratic Lyapunov function; {why}{agent}"
    if search_a:
        failing = sorted({i for b in res.blocks if not b.status.startswith("verified") for i in b.states})
        out["failing_states"] = [names[i] for i in failing]
        sel = np.ix_(failing, failing)
        lo, hi, count = 0.0, a, 0
        while hi - lo > A_CERT_TOL:
            mid = 0.5 * (lo + hi)
            _, a0_m, a_v_m, ok_m = _family(ev, vertex_actions, mid)
            count += 1
            if ok_m and common_lyapunov(a_v_m[:, failing][:, :, failing], a0_m[sel]).certified:
                lo = mid
            else:
                hi = mid
        out["max_certified_a"] = lo
        out["max_certified_a_evaluations"] = count
        claim += f". A common quadratic Lyapunov function exists up to a = {lo:.3f} (bisection to {A_CERT_TOL:g})"
    out["claim"] = claim
    return out
