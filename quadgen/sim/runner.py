"""Fly whole episodes and log them: one place for `simulate`, `evaluate`, `optimize-gains` and tests."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from quadgen.model import layout
from quadgen.sim.flight import BatchedFlight

#: A policy maps observations (N, 12) to actions (N, 5) in [-1, 1].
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

    @property
    def agent_err(self) -> np.ndarray:
        """||e_eta|| at the end of each of the T agent steps (T, N): what eq (26) rewards."""
        return self.err_norm[1:]


def fly(flight: BatchedFlight, seeds: list[int], policy: Policy | None = None,
        gains: np.ndarray | None = None) -> FlightLog:
    """One episode for every vehicle, with a policy (online tuning) or fixed gains (N, 10) or (10,)."""
    n, steps = flight.num_envs, flight.episode_steps
    res = flight.reset(seeds)
    xs, refs, errs = [res.x], [res.ref], [res.err_norm]
    gain_log, act_log, thrust_log, sat_log = [], [], [], []
    if policy is None:  # fixed gains for the whole flight: the given ones, else the manual gains
        fixed = np.broadcast_to(np.asarray(flight.manual_gains if gains is None else gains, float),
                                (n, layout.N_GAINS)).copy()
        no_action = np.zeros((n, layout.N_TUNED))
    for _ in range(steps):
        if policy is not None:
            action = np.clip(np.asarray(policy(res.obs), dtype=float).reshape(n, layout.N_TUNED), -1, 1)
            g = flight.gains_for_action(action)
        else:
            g, action = fixed, no_action
        res = flight.agent_step(g)
        xs.append(res.x)
        refs.append(res.ref)
        errs.append(res.err_norm)
        gain_log.append(g[:, list(layout.TUNED_INDEX)])
        act_log.append(action)
        thrust_log.append(res.thrust)
        sat_log.append(res.saturated)
    t = np.arange(steps + 1) * flight.params.agent.period_s
    return FlightLog(t=t, x=np.array(xs), ref=np.array(refs), err_norm=np.array(errs), gains=np.array(gain_log),
                     actions=np.array(act_log), thrust=np.array(thrust_log), saturated=np.array(sat_log))
