"""Batched flight core: N vehicles flying one trajectory under one scenario on a generated backend.

One agent step (Ts = 0.05 s) is ``steps_per_agent`` controller steps (20 at 400 Hz) of the generated
``closed_loop_step`` (controller on the measured state, motor lag, RK4 plant, ground contact), with
the gains held.  The environment, ``quadgen simulate`` and ``quadgen evaluate`` all fly through this.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quadgen.model import layout
from quadgen.model.params import Params
from quadgen.sim.scenarios import DisturbanceProcess

_ETA = slice(6, 9)
_POS = slice(0, 3)
_E_ETA = slice(layout.AUX.index("e_phi"), layout.AUX.index("e_psi") + 1)


def wrap(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


@dataclass
class AgentStepResult:
    """What one agent step returns, all (N, ...) arrays."""

    obs: np.ndarray        # S = [p, eta, e_p, e_eta] as the vehicle measures them (N, 12)
    err_norm: np.ndarray   # ||e_eta|| of the true attitude at the end of the step (N,)
    x: np.ndarray          # true plant state (N, 12)
    ref: np.ndarray        # reference at the end of the step (N, layout.N_REF)
    saturated: np.ndarray  # fraction of controller steps with a motor at a limit (N,)
    thrust: np.ndarray     # last motor thrust command (N, 4)


class BatchedFlight:
    """State of N vehicles along one episode; ``reset`` then ``agent_step`` until ``done``."""

    def __init__(self, params: Params, trajectory, scenario, num_envs: int, backend,
                 feedforward: bool = False) -> None:
        self.params = params
        self.trajectory = trajectory
        self.scenario = scenario
        self.num_envs = int(num_envs)
        self.backend = backend
        self.k_per_agent = params.steps_per_agent
        self.dt = params.controller.dt
        self.episode_steps = int(round(trajectory.duration / params.agent.period_s))
        n_ctrl = self.episode_steps * self.k_per_agent
        t = np.arange(n_ctrl + 1) * self.dt
        # (n_ctrl + 1, N_REF): position and yaw, with velocity/acceleration feed-forward if asked.
        self.feedforward = bool(feedforward)
        self.ref_table = np.ascontiguousarray(trajectory.reference_table(t, self.feedforward), dtype=float)
        self.manual_gains = params.gains.to_vector()
        self.a = np.full((self.num_envs, 1), params.agent.gain_law_a)
        self.hover = params.vehicle.m * params.vehicle.g / 4
        self.disturbance = None
        # Only Dryden turbulence uses the airspeed (its time scales); skip the work otherwise.
        self._needs_airspeed = bool(getattr(scenario, "turbulence", True))
        self._zero_n = np.zeros(self.num_envs)
        self.k = 0
        self.agent_k = 0

    # ------------------------------------------------------------------ episode control
    def reset(self, seeds: Sequence[int]) -> AgentStepResult:
        """Every vehicle on the ground (at rest) at the trajectory's start point."""
        n = self.num_envs
        r0 = self.ref_table[0]
        self.x = np.zeros((n, layout.N_STATE))
        self.x[:, 0:3] = r0[0:3]
        self.x[:, 2] = np.minimum(r0[2], 0.0)
        self.x[:, 8] = r0[3]
        self.motors = np.full((n, 4), self.hover)
        self.ctrl = np.zeros((n, layout.N_CTRL))
        self.gains = np.tile(self.manual_gains, (n, 1))
        if self.disturbance is None:
            self.disturbance = DisturbanceProcess(self.scenario, n, self.dt, list(seeds))
        else:
            self.disturbance.reset(list(seeds))
        self.k = 0
        self.agent_k = 0
        noise = np.zeros((n, layout.N_STATE))
        return self._result(noise, np.zeros((n, layout.N_AUX)), np.zeros(n), np.tile(self.hover, (n, 4)))

    @property
    def done(self) -> bool:
        """True once the episode's last agent step has been flown."""
        return self.agent_k >= self.episode_steps

    def gains_for_action(self, action: np.ndarray) -> np.ndarray:
        """Eq (22) through the generated gain law: the full gain vector for each vehicle."""
        action = np.asarray(action, dtype=float).reshape(self.num_envs, layout.N_TUNED)
        k0 = np.tile(self.manual_gains[list(layout.TUNED_INDEX)], (self.num_envs, 1))
        gains = np.tile(self.manual_gains, (self.num_envs, 1))
        gains[:, list(layout.TUNED_INDEX)] = self.backend.gain_law(k0, action, self.a)
        return gains

    def agent_step(self, gains: np.ndarray) -> AgentStepResult:
        """Fly one agent period with ``gains`` (N, 10) held."""
        if self.done:
            raise RuntimeError("episode is over: call reset()")
        self.gains = np.ascontiguousarray(gains, dtype=float)
        n = self.num_envs
        sat = np.zeros(n)
        for _ in range(self.k_per_agent):
            self.k += 1
            t = self.k * self.dt
            ref = np.broadcast_to(self.ref_table[self.k - 1], (n, layout.N_REF))  # a stride-0 view
            if self._needs_airspeed:
                rel = self.x[:, 3:6] - self.disturbance.mean_wind_ned
                airspeed = np.sqrt(np.einsum("ij,ij->i", rel, rel))
            else:
                airspeed = self._zero_n
            d, noise, lag = self.disturbance.step(t, -self.x[:, 2], airspeed)
            self.x, self.motors, self.ctrl, thrust, aux = self.backend.closed_loop_step(
                self.x, self.motors, self.ctrl, ref, self.gains, d, noise, lag
            )
            sat += aux[:, layout.AUX.index("saturated")]
        self.agent_k += 1
        return self._result(noise, aux, sat / self.k_per_agent, thrust)

    # ------------------------------------------------------------------ observation
    def _result(self, noise: np.ndarray, aux: np.ndarray, sat: np.ndarray, thrust: np.ndarray) -> AgentStepResult:
        ref = np.broadcast_to(self.ref_table[self.k], (self.num_envs, layout.N_REF)).copy()
        meas = self.x + noise
        if self.k == 0:
            e_eta_meas = np.zeros((self.num_envs, 3))
            e_eta_meas[:, 2] = wrap(ref[:, 3] - meas[:, 8])
        else:
            e_eta_meas = aux[:, _E_ETA]
        # The controller's error uses the measured attitude; the reported error uses the true one.
        e_true = e_eta_meas + noise[:, _ETA]
        e_true[:, 2] = wrap(e_true[:, 2])
        obs = np.concatenate([meas[:, _POS], meas[:, _ETA], ref[:, 0:3] - meas[:, _POS], e_eta_meas], axis=1)
        return AgentStepResult(obs=obs, err_norm=np.linalg.norm(e_true, axis=1), x=self.x.copy(), ref=ref,
                               saturated=sat, thrust=thrust)
