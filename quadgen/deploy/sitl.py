"""Software in the loop: the compiled float flight C (controller + actor + autopilot) flies the
Python plant.

`quadgen sitl [CHECKPOINT] [--scenario S] [--json]` flies the 45 s task (the `paper` trajectory of
the parameters) with

- the plant: the generated `motor_step` (the motor law, eq M3) and `plant_step` of a simulator
  backend (`quadgen.sim.engine.backend`, double), with the scenario's disturbance, measurement noise and
  motor-lag factor (the vehicle's motor time constant, or the scenario's) from
  `quadgen.sim.conditions.disturbance_process.DisturbanceProcess`,
  stepped exactly as `quadgen.sim.engine.flight.BatchedFlight`
  steps it (same reset, same reference sample, same disturbance call order);
- the reference: the trajectory streamed as the trajectory_setpoint PX4 receives in Offboard
  (:mod:`quadgen.deploy.sitl_setpoints`: position and yaw, velocity and acceleration as the feed-forward
  choice of the PX4 harness sends them, NaN where it does not; by default a fresh setpoint every
  controller step, or at ``stream_hz``), passed through the PX4 module's flight-mode unit
  (``quadgen_modes.c``, :mod:`quadgen.deploy.sitl_modes`) exactly as ``QuadgenRl::reference()`` calls
  it: Offboard, armed, a mode quadgen flies, the setpoint fresh while younger than QG_SP_TIMEOUT.
  What the autopilot gets is the unit's output: the setpoint, a held heading where its yaw is NaN,
  the hold point when the setpoints stop;
- the controller: `quadgen_autopilot_step` of the flight C, single precision, built with the host C
  compiler into the per-user build cache and called through ctypes once per controller step.  It
  measures `x + noise`, runs the actor every agent step and holds the tuned gains in between.

The score is the one of `quadgen.sim.scoring.metrics`: the RMSE of ||e_eta|| of the true attitude,
sampled at the 900 agent steps (the controller's e_eta of the last controller step of each agent
period, corrected by the attitude noise, yaw wrapped), its maximum, the six eq (26) bin counts and
their reward sum.  With the same actor, this equals the Python-only evaluation
(`quadgen.sim.engine.runner.fly` with the compressed actor the C computes,
`quadgen.codegen.actor_quant.policy`) to float precision (tests/test_sitl.py: 1.1e-6 relative on
`nominal`): the paper's reference has no feed-forward (NaN in the setpoint, zero to the controller)
and a fresh setpoint every step, which the unit passes through.  With measurement noise the two agree
statistically, not sample for sample: the flight code builds the actor's observation from the measurement of the
controller step it runs in, the Python environment from the previous step's (one noise draw apart).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadgen.deploy.autopilot_export import STATUS_NAMES, HostAutopilot
from quadgen.deploy.sitl_modes import POSE, SP_TIMEOUT_S, OffboardModes
from quadgen.deploy.sitl_setpoints import SetpointStream, feedforward_name, offboard_stream, step_times_us
from quadgen.model import layout
from quadgen.model.params import Params, load_params
from quadgen.sim.conditions.disturbance_process import DisturbanceProcess
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.reference.trajectories import get_trajectory
from quadgen.sim.scoring import metrics

_ETA = slice(6, 9)


@dataclass
class SitlResult:
    """One SITL flight: the metrics and the agent-rate time series."""

    scenario: str
    rmse: float
    max_err: float
    bin_counts: list[int]
    reward: float
    t: np.ndarray          # (T,) time of each agent step (s)
    err_norm: np.ndarray   # (T,) ||e_eta|| of the true attitude at each agent step
    gains: np.ndarray      # (T, 5) tuned gains held over each agent step
    actions: np.ndarray    # (T, 5)
    status_counts: dict[str, int] = field(default_factory=dict)  # controller steps with each status bit
    wall_s: float = 0.0
    feedforward: str = "none"  # the harness's feed-forward choice the setpoints were streamed with
    setpoints: SetpointStream | None = None  # the trajectory_setpoint stream flown
    reference: np.ndarray | None = None  # (S, N_REF) the flight-mode unit's reference of each controller step
    pose: np.ndarray | None = None       # (S, 4) the measured x, y, z, psi the unit was given at each step
    mode_events: dict[str, int] = field(default_factory=dict)  # the unit's events (quadgen_modes.h), counted

    def to_json(self) -> dict[str, Any]:
        """The `--json` report."""
        return {"rmse": self.rmse, "max_err": self.max_err, "bin_counts": self.bin_counts,
                "reward": self.reward, "scenario": self.scenario, "n_steps": int(self.err_norm.size),
                "status_counts": self.status_counts, "feedforward": self.feedforward,
                "mode_events": {k: v for k, v in self.mode_events.items() if v}, "wall_s": round(self.wall_s, 3)}


def run_sitl(actor_arrays: Mapping[str, np.ndarray], params: Params | None = None, scenario: str | Any = "nominal",
             seed: int = 0, backend: str = "c", actor_enabled: bool = True,
             trajectory: str | Any = "paper", autopilot: HostAutopilot | None = None,
             feedforward: bool | str = False, plant: Any = None, *, observation: str,
             stream_hz: float | None = None, setpoints: SetpointStream | None = None,
             sp_timeout_s: float = SP_TIMEOUT_S) -> SitlResult:
    """Fly one episode with the compiled autopilot in the loop (see the module docstring).

    ``feedforward``: the harness's choice (``full``, ``velocity``, ``none``; True is ``full``, False
    ``none``).  ``stream_hz``: the setpoint rate (None: one per controller step).  ``setpoints``: fly
    this stream instead of the trajectory's (times from the first controller step; the trajectory still
    gives the start point).  ``sp_timeout_s``: QG_SP_TIMEOUT.

    ``plant`` (a :class:`quadgen.sim.conditions.plant_params.PlantSpec`): the simulated vehicle, when it differs
    from the model the autopilot is generated for (``params``): the plant backend takes its P, the
    scenario its drag and motor lag.  ``observation``: the actor's observation kind (the checkpoint's;
    the autopilot is rendered for it).  It has no default: an actor flown on another kind's vector
    leaves its envelope, and the guard silently flies the manual gains instead."""
    params = params if params is not None else load_params()
    scen = get_scenario(scenario) if isinstance(scenario, str) else scenario
    traj = get_trajectory(trajectory, params.trajectory) if isinstance(trajectory, str) else trajectory
    if plant is not None:
        scen = plant.scenario(scen)
    plant_params = plant.params if plant is not None else params
    plant_be = load_backend(backend if isinstance(backend, str) else backend.name, plant_params) \
        if isinstance(backend, str) or plant is not None else backend
    ap = autopilot if autopilot is not None else HostAutopilot.build(actor_arrays, params, actor_enabled,
                                                                     observation=observation)
    if autopilot is not None:
        ap.configure(params, actor_enabled=actor_enabled)
    k_agent, dt = ap.steps_per_agent, params.controller.dt
    if k_agent != params.steps_per_agent:
        raise ValueError(f"autopilot built for {k_agent} steps per agent step, parameters say "
                         f"{params.steps_per_agent}")
    n_agent = int(round(traj.duration / params.agent.period_s))
    n_ctrl = n_agent * k_agent
    ff = feedforward_name(feedforward)
    stream = setpoints if setpoints is not None else offboard_stream(traj, n_ctrl, dt, ff, stream_hz)
    modes = OffboardModes(stream, dt, sp_timeout_s)
    now_us = step_times_us(n_ctrl, dt)
    latest = stream.latest(now_us)

    # Initial condition as BatchedFlight.reset: at rest on the ground below the start point.
    start_pose = np.asarray(traj.reference(np.zeros(1)), dtype=float)[0]
    x = np.zeros(layout.N_STATE)
    x[0:3] = start_pose[0:3]
    x[2] = min(start_pose[2], 0.0)
    x[8] = start_pose[3]
    hover = params.vehicle.m * params.vehicle.g / 4
    motors = np.full((1, 4), hover)
    dist = DisturbanceProcess(scen, 1, dt, [int(seed)], vehicle_motor_tau_s=plant_params.vehicle.motor_tau_s)
    mean_wind = dist.mean_wind_ned[0]

    err = np.zeros(n_agent)
    gains = np.zeros((n_agent, layout.N_TUNED))
    actions = np.zeros((n_agent, layout.N_TUNED))
    refs = np.zeros((n_ctrl, layout.N_REF))
    poses = np.zeros((n_ctrl, len(POSE)))
    bit_counts = dict.fromkeys(STATUS_NAMES, 0)
    x_b = x.reshape(1, -1)
    start = time.perf_counter()
    for k in range(1, n_ctrl + 1):
        airspeed = np.array([np.linalg.norm(x_b[0, 3:6] - mean_wind)])
        d, noise, lag = dist.step(k * dt, -x_b[:, 2], airspeed)
        meas = x_b[0] + noise[0]
        _, ref = modes.step(int(now_us[k - 1]), int(latest[k - 1]), meas)
        refs[k - 1], poses[k - 1] = ref, meas[list(POSE)]
        status, out = ap.step(meas, ref)
        for bit in bit_counts:
            if status & bit:
                bit_counts[bit] += 1
        motors = plant_be.motor_step(motors, np.reshape(out["T"], (1, 4)), lag)
        x_b = plant_be.plant_step(x_b, motors, d)
        if k % k_agent == 0:
            j = k // k_agent - 1
            e = out["e_eta"] + noise[0, _ETA]
            e[2] = plant_be.call("wrap_angle", e[2:3].reshape(1, 1))[0][0, 0]  # the registry's wrap
            err[j] = float(np.linalg.norm(e))
            gains[j], actions[j] = out["k"], out["n"]
    wall = time.perf_counter() - start
    fm = metrics.FlightMetrics.from_errors(err)
    return SitlResult(
        scenario=scen.name, rmse=fm.rmse, max_err=fm.max_err, bin_counts=list(fm.bin_counts),
        reward=fm.reward_sum, t=np.arange(1, n_agent + 1) * params.agent.period_s, err_norm=err,
        gains=gains, actions=actions, status_counts={STATUS_NAMES[b]: c for b, c in bit_counts.items() if c},
        wall_s=wall, feedforward=ff, setpoints=stream, reference=refs, pose=poses, mode_events=modes.event_counts,
    )
