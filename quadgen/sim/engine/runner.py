"""Fly whole episodes and log them: one place for `simulate`, `evaluate`, `optimize-gains` and tests.

Every flight is checked against the flight envelope here, once, whichever backend flew it
(:mod:`quadgen.sim.engine.divergence`): :attr:`FlightLog.divergence` says, per vehicle, where it diverged."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from quadgen.model import layout
from quadgen.model.guard import GUARD_STATE_INIT
from quadgen.sim.engine.divergence import Divergence, divergences
from quadgen.sim.engine.flight import BatchedFlight

#: A policy maps observations (N, 12) to actions (N, 5) in [-1, 1]; one with an ``observation``
#: attribute (an observation kind, layout.OBSERVATIONS) gets that kind's observation.
Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class FlightLog:
    """Time series at the agent rate (index 0 is the initial state), batched over N vehicles."""

    t: np.ndarray          # (T+1,)
    x: np.ndarray          # (T+1, N, 12) true state
    ref: np.ndarray        # (T+1, N, layout.N_REF)
    err_norm: np.ndarray   # (T+1, N) ||e_eta|| of the true attitude
    gains: np.ndarray      # (T, N, 5) tuned gains held over each agent step
    actions: np.ndarray    # (T, N, 5)
    thrust: np.ndarray     # (T, N, 4) last motor command of each agent step
    saturated: np.ndarray  # (T, N) fraction of controller steps with a motor at a limit
    meta: dict = field(default_factory=dict)
    #: Per vehicle, where its flight left the flight envelope (None: it did not; quadgen.sim.engine.divergence).
    divergence: list[Divergence | None] = field(default_factory=list)

    @property
    def agent_err(self) -> np.ndarray:
        """||e_eta|| at the end of each of the T agent steps (T, N): what eq (26) rewards."""
        return self.err_norm[1:]

    @property
    def diverged(self) -> np.ndarray:
        """(N,) True where the vehicle's flight diverged."""
        return np.array([d is not None for d in self.divergence], dtype=bool)


def fly(flight: BatchedFlight, seeds: list[int], policy: Policy | None = None,
        gains: np.ndarray | None = None, guard: Mapping[str, np.ndarray] | None = None) -> FlightLog:
    """One episode for every vehicle, with a policy (online tuning) or fixed gains (N, 10) or (10,).

    ``guard``: the deployed agent's training envelope (actor arrays ``env_center`` and
    ``env_inv_halfwidth``, quadgen/deploy/envelope.py): the policy's action goes through the generated
    run-time guard (``agent_guard``, quadgen/model/guard.py) exactly as the C autopilot applies it."""
    n, steps = flight.num_envs, flight.episode_steps
    kind = getattr(policy, "observation", None)  # a policy made for one observation kind flies it
    if policy is not None and kind is not None:
        flight.observation = kind
    res = flight.reset(seeds)
    if guard is not None:
        center = np.asarray(guard["env_center"], dtype=float)
        inv_half = np.asarray(guard["env_inv_halfwidth"], dtype=float)
        g_state = np.tile(np.asarray(GUARD_STATE_INIT, dtype=float), (n, 1))
        prev_err, prev_sat = np.zeros(n), np.zeros(n)  # the autopilot's state at rest
    weights = []
    xs, refs, errs = [res.x], [res.ref], [res.err_norm]
    gain_log, act_log, thrust_log, sat_log = [], [], [], []
    if policy is None:  # fixed gains for the whole flight: the given ones, else the manual gains
        fixed = np.broadcast_to(np.asarray(flight.manual_gains if gains is None else gains, float),
                                (n, layout.N_GAINS)).copy()
        no_action = np.zeros((n, layout.N_TUNED))
        held = iter(flight.agent_steps(fixed, steps))  # the whole episode in as few C calls as it allows
    for _ in range(steps):
        if policy is not None:
            action = np.clip(np.asarray(policy(res.obs), dtype=float).reshape(n, layout.N_TUNED), -1, 1)
            if guard is not None:
                u = (np.asarray(res.obs, dtype=float) - center) * inv_half
                action, g_state, _ = flight.backend.call("agent_guard", u, prev_err[:, None], prev_sat[:, None],
                                                         g_state, action)
                weights.append(g_state[:, 2].copy())
            g = flight.gains_for_action(action)
        else:
            g, action = fixed, no_action
        res = flight.agent_step(g) if policy is not None else next(held)
        xs.append(res.x)
        refs.append(res.ref)
        errs.append(res.err_norm)
        gain_log.append(g[:, list(layout.TUNED_INDEX)])
        act_log.append(action)
        thrust_log.append(res.thrust)
        sat_log.append(res.saturated)
        if guard is not None:
            prev_err = np.linalg.norm(res.e_eta, axis=1)  # the controller's e_eta of its last step
            prev_sat = np.asarray(res.saturated, dtype=float)
    t = np.arange(steps + 1) * flight.params.agent.period_s
    meta = {"guard_weight": np.array(weights)} if guard is not None else {}
    x, ref, err = np.array(xs), np.array(refs), np.array(errs)
    return FlightLog(t=t, x=x, ref=ref, err_norm=err, gains=np.array(gain_log), actions=np.array(act_log),
                     thrust=np.array(thrust_log), saturated=np.array(sat_log), meta=meta,
                     divergence=divergences(t, x, ref, err))
