"""Batched flight core: N vehicles flying one trajectory under one scenario on a generated backend.

One agent step (Ts = 0.05 s) is ``steps_per_agent`` controller steps (20 at 400 Hz) of the generated
``closed_loop_step`` (controller on the measured state, motor lag, RK4 plant, ground contact), with
the gains held.  The environment, ``quadgen simulate`` and ``quadgen evaluate`` all fly through this.

Plant mismatch.  ``plant_params`` (or :meth:`BatchedFlight.set_plant` with one parameter vector P per
vehicle) makes the simulated vehicle differ from the controller's model (mass, inertia, arm, Tmax).
The symbolic model is unchanged: where the plant's P differs from the controller's, each controller
period calls the backend's ``controller_step`` with the controller's P and ``plant_step`` with the
plant's P (a second backend of the same kind bound to it), with the motor lag and the measurement
noise applied exactly as ``closed_loop_step`` does (the backend's ``motor_step``, eq M3 of the motor
law in quadgen/model/motor.py; the controller measuring ``x + noise``).  Where they are equal the
fused ``closed_loop_step`` call stays.

Per-vehicle references.  :meth:`BatchedFlight.set_reference_table` gives each vehicle its own
reference (all of one duration, so the episode still ends for every vehicle together): what domain
randomisation uses to fly different trajectories in one batch.

The flight loop.  On the C backend the controller steps of an agent step run in the generated flight
loop (:mod:`quadgen.sim.engine.flight_loop`, generated/c/host/quadgen_flight.c): one call per agent step, or
with the gains held (:meth:`BatchedFlight.agent_steps`) one per block of disturbances (a whole episode
where nothing is random).  It flies bit for bit what the loop in Python over ``closed_loop_step``
flies, the readable reference that the NumPy and CasADi backends (and ``loop = "python"``) take.
There the gain law and the end-of-step view (observation, errors, eq (26) reward) are one C call each
too (:mod:`quadgen.sim.engine.agent_view`), with the same results as :meth:`BatchedFlight._result`'s calls.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadgen.model import layout
from quadgen.model.params import Params
from quadgen.sim.conditions import changes as changes_mod
from quadgen.sim.conditions.disturbance_process import DisturbanceProcess
from quadgen.sim.conditions.plant_params import PlantSpec
from quadgen.sim.engine.agent_view import AgentView
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.engine.flight_loop import CFlightLoop, Records, supports

_ETA = slice(6, 9)
_E_ETA = slice(layout.AUX.index("e_phi"), layout.AUX.index("e_psi") + 1)


def observation_kind(kind: str) -> str:
    """``kind`` if it is an observation kind of the model (layout.OBSERVATIONS), else a ValueError."""
    if kind not in layout.OBSERVATIONS:
        raise ValueError(f"unknown observation {kind!r}; valid: {', '.join(layout.OBSERVATIONS)}")
    return kind


@dataclass(slots=True)
class AgentStepResult:
    """What one agent step returns, all (N, ...) arrays."""

    obs: np.ndarray        # S of the flight's observation kind as the vehicle measures it (N, 12)
    e_eta: np.ndarray      # the controller's attitude error e_eta on the measured attitude (N, 3)
    err_norm: np.ndarray   # ||e_eta|| of the true attitude at the end of the step (N,)
    x: np.ndarray          # true plant state (N, 12)
    ref: np.ndarray        # reference at the end of the step (N, layout.N_REF)
    saturated: np.ndarray  # fraction of controller steps with a motor at a limit (N,)
    thrust: np.ndarray     # last motor thrust command (N, 4)
    reward: np.ndarray     # eq (26) of err_norm, the generated reward (N,)
    obs_f32: np.ndarray    # obs as float32 with its non-finite elements 0: what the agent's networks take (N, 12)
    diverged: np.ndarray   # True where err_norm or an element of x is not finite (N,)


class PlantMismatch:
    """A backend whose ``closed_loop_step`` runs the controller on ``controller``'s P and the plant on
    ``plant``'s P: ``controller_step`` on the measurement ``x + noise``, the motor law ``motor_step``
    (eq M3), then ``plant_step`` with the lagged thrusts (the registry's ``closed_loop_step``,
    quadgen/model/functions.py, in three calls).  Everything else is the controller's backend."""

    def __init__(self, controller: Any, plant: Any) -> None:
        self.controller = controller
        self.plant = plant

    def __getattr__(self, name: str) -> Any:
        return getattr(self.controller, name)

    def closed_loop_step(self, x, motors, ctrl, ref, gains, d, noise, lag):  # the Backend's signature
        ctrl_next, thrust, aux = self.controller.controller_step(ctrl, x + noise, ref, gains)
        motors_next = self.plant.motor_step(motors, thrust, lag)
        return self.plant.plant_step(x, motors_next, d), motors_next, ctrl_next, thrust, aux


class BatchedFlight:
    """State of N vehicles along one episode; ``reset`` then ``agent_step`` until ``done``."""

    def __init__(self, params: Params, trajectory, scenario, num_envs: int, backend,
                 feedforward: bool = False, plant_params: Params | None = None, observation: str = "paper") -> None:
        self.params = params
        self.observation = observation_kind(observation)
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
        #: The flown vehicle's motor time constant (s, eq M1): the plant's, where the scenario sets none.
        self.vehicle_motor_tau_s = (plant_params if plant_params is not None else params).vehicle.motor_tau_s
        self.disturbance = None
        # Only Dryden turbulence uses the airspeed (its time scales); skip the work otherwise.
        self._needs_airspeed = bool(getattr(scenario, "turbulence", True))
        self._zero_n = np.zeros(self.num_envs)
        self.k = 0
        self.agent_k = 0
        self._plant: Any = None  # the plant's backend on the mismatch path, else None (fused step)
        self.set_plant(plant_params.to_vector() if plant_params is not None else None)
        #: "auto": the generated C flight loop where the backend has it; "python": the loop in Python.
        self.loop = "auto"
        self._loop_c: CFlightLoop | None = None
        self._prepared: dict[str, Any] = {}
        self._view_c: AgentView | None = None
        #: A condition that changes during the flight (quadgen/sim/conditions/changes.py), None: none.
        self.changes: changes_mod.Condition | None = None
        self._draw: changes_mod.ChangeDraw | None = None
        #: The observation's memory of each vehicle (a kind of layout.MEMORY_KINDS; :meth:`_remember`).
        self.memory = np.zeros((num_envs, layout.N_MEMORY))
        self._applied: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------------ plant and references
    def set_plant(self, plant_P: np.ndarray | None) -> None:
        """The simulated vehicle's P (layout.PARAMS): (N_PARAMS,) for all vehicles, (N, N_PARAMS) one
        per vehicle, None for the controller's.  Equal to the controller's P: the fused step."""
        self._step: Any = self.backend
        self.plant_P = None
        if plant_P is None:
            return
        model = np.asarray(self.backend.P, dtype=float)
        P = np.array(plant_P, dtype=float)
        if P.shape not in ((model.size,), (self.num_envs, model.size)):
            raise ValueError(f"plant P must have shape ({model.size},) or ({self.num_envs}, {model.size}), "
                             f"got {P.shape}")
        if np.array_equal(np.broadcast_to(P, (self.num_envs, model.size)),
                          np.broadcast_to(model, (self.num_envs, model.size))):
            return
        if self._plant is None:
            self._plant = load_backend(self.backend.name, self.params, threads=getattr(self.backend, "threads", 1),
                                       exact=getattr(self.backend, "exact", True))
        self.plant_P = P
        # Each backend takes a per-vehicle P: (N, k) rows for C and NumPy, (k, N) columns for CasADi's map.
        self._plant.P = np.ascontiguousarray(P.T if (P.ndim == 2 and self._plant.name == "casadi") else P)
        self._step = PlantMismatch(self.backend, self._plant)

    def set_changes(self, condition: changes_mod.Condition | None) -> None:
        """Fly ``condition`` from the next :meth:`reset` on (None: the vehicle stays as it is): each
        vehicle draws its change times and factors from its seed, and at every agent step (0.05 s) the
        plant's P (mass, Tmax) and the motor time constant follow them; the controller is not told."""
        self.changes = condition
        self._draw = None

    @property
    def change_draw(self) -> changes_mod.ChangeDraw | None:
        """This episode's drawn changes (each vehicle's times and factors), None without a condition."""
        return self._draw

    def _apply_changes(self) -> None:
        """The plant and the motor lag of the current agent step under the drawn changes."""
        draw = self._draw
        assert draw is not None
        t = self.agent_k * self.params.agent.period_s
        mult = draw.multipliers(t)
        if draw.has_motor_thrust:
            mult["motor_thrust"] = draw.motor_thrust(t)
        if draw.has_wind:
            speed, turn = draw.wind(t)
            mult["wind"] = np.column_stack([speed, turn])
        if self._applied and all(np.array_equal(mult[q], self._applied[q]) for q in mult):
            return
        self._applied = mult
        P = self._base_P.copy()
        plant_changed = False
        for quantity, m in mult.items():
            if quantity == "motor_tau":
                self.disturbance.set_motor_tau(self._base_tau * m)
            elif quantity == "motor_thrust":
                self.disturbance.set_motor_loss(1.0 - m)
            elif quantity == "wind":              # the episode's mean wind, its speed scaled, turned about z
                c, sn = np.cos(m[:, 1]), np.sin(m[:, 1])
                w = self._base_wind
                self.disturbance.set_mean_wind(m[:, :1] * np.column_stack([c * w[:, 0] - sn * w[:, 1],
                                                                           sn * w[:, 0] + c * w[:, 1], w[:, 2]]))
            for i, power in changes_mod.plant_powers(quantity):
                P[:, i] *= m ** power
                plant_changed = True
        if plant_changed:
            self.set_plant(P)

    @property
    def mismatch(self) -> bool:
        """True when the plant differs from the controller's model (the two-call step)."""
        return self._step is not self.backend or isinstance(self.backend, PlantMismatch)

    def set_reference_table(self, table: np.ndarray) -> None:
        """A reference per vehicle: ``table`` (episode controller steps + 1, N, layout.N_REF), or one
        for all ((steps + 1, layout.N_REF)); the episode length stays the trajectory's."""
        table = np.ascontiguousarray(table, dtype=float)
        steps = self.episode_steps * self.k_per_agent + 1
        if table.shape not in ((steps, layout.N_REF), (steps, self.num_envs, layout.N_REF)):
            raise ValueError(f"reference table must have shape ({steps}, [{self.num_envs},] {layout.N_REF}), "
                             f"got {table.shape}")
        self.ref_table = table

    # ------------------------------------------------------------------ episode control
    def reset(self, seeds: Sequence[int], overrides: Any = None) -> AgentStepResult:
        """Every vehicle on the ground (at rest) at the trajectory's start point; ``overrides``: the
        episode's per-vehicle disturbance magnitudes (domain randomisation's ``EpisodeOverrides``)."""
        n = self.num_envs
        r0 = np.broadcast_to(self.ref_table[0], (n, layout.N_REF))
        self.x = np.zeros((n, layout.N_STATE))
        self.x[:, 0:3] = r0[:, 0:3]
        self.x[:, 2] = np.minimum(r0[:, 2], 0.0)
        self.x[:, 8] = r0[:, 3]
        self.motors = np.full((n, 4), self.hover)
        self.ctrl = np.zeros((n, layout.N_CTRL))
        self.gains = np.tile(self.manual_gains, (n, 1))
        if self.disturbance is None:
            self.disturbance = DisturbanceProcess(self.scenario, n, self.dt, list(seeds),
                                                  vehicle_motor_tau_s=self.vehicle_motor_tau_s)
            if overrides is not None:
                self.disturbance.reset(list(seeds), overrides)
        else:
            self.disturbance.reset(list(seeds), overrides)
        self.k = 0
        self.agent_k = 0
        if self.changes is not None:
            n_p = np.asarray(self.backend.P).size
            if self._draw is None:  # the plant before any change: the one set_plant was given
                self._base_P = np.array(np.broadcast_to(self.plant_P if self.plant_P is not None
                                                        else self.backend.P, (n, n_p)), dtype=float)
            self._draw = changes_mod.draw(self.changes, list(seeds))
            self._base_tau = self.disturbance.episode_motor_tau_s
            self._base_wind = self.disturbance.mean_wind_ned
            self._applied = {}
        # The outer derivative filters start at rest for the first measurement (z = u = -k_P1,xy p - v),
        # as the autopilot's first step does (quadgen_autopilot_absorb_reset, on the measurement of that
        # step: the initial state with the first step's sensor noise): a start away from the origin
        # does not kick the attitude reference.  At the origin without noise this is zero.
        self.ctrl[:, 0:2] = self.backend.call("outer_filter_rest", self.x + self._next_noise(),
                                              np.tile(self.manual_gains, (n, 1)))[0]
        noise = np.zeros((n, layout.N_STATE))
        self.memory = np.zeros((n, layout.N_MEMORY))
        return self._result(noise, np.zeros((n, layout.N_AUX)), np.zeros(n), np.tile(self.hover, (n, 4)))

    @property
    def done(self) -> bool:
        """True once the episode's last agent step has been flown."""
        return self.agent_k >= self.episode_steps

    def gains_for_action(self, action: np.ndarray, clip: bool = False) -> np.ndarray:
        """Eq (22) through the generated ``gains_from_action``: the full gain vector for each vehicle
        (``clip``: the action clipped to [-1, 1] first, as ``numpy.clip``, what an environment does to an
        action outside its space)."""
        action = np.asarray(action, dtype=float).reshape(self.num_envs, layout.N_TUNED)
        view = self._view()
        if view is not None:  # the same batch function, called on bound buffers
            return view.gains(self.manual_gains, action, self.a, clip)
        if clip:
            action = np.clip(action, -1.0, 1.0)
        manual = np.broadcast_to(self.manual_gains, (self.num_envs, layout.N_GAINS))
        return self._call("gains_from_action", manual, action, self.a)[0]

    def agent_step(self, gains: np.ndarray) -> AgentStepResult:
        """Fly one agent period with ``gains`` (N, 10) held."""
        if self.agent_k >= self.episode_steps:
            raise RuntimeError("episode is over: call reset()")
        if self._draw is not None:
            self._apply_changes()
        self.gains = np.ascontiguousarray(gains, dtype=float)
        loop = self._c_loop()
        if loop is not None:  # the whole agent step in one call of the generated flight loop
            return self._agent_step_c(loop)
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
            self.x, self.motors, self.ctrl, thrust, aux = self._step.closed_loop_step(
                self.x, self.motors, self.ctrl, ref, self.gains, d, noise, lag
            )
            sat += aux[:, layout.AUX.index("saturated")]
        self.agent_k += 1
        return self._result(noise, aux, sat / self.k_per_agent, thrust)

    def agent_steps(self, gains: np.ndarray, count: int) -> list[AgentStepResult]:
        """``count`` agent steps with ``gains`` (N, 10) held: what as many calls of :meth:`agent_step`
        return, flown in as few calls of the C flight loop as the disturbances allow."""
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or \
                not 0 < count <= self.episode_steps - self.agent_k:
            raise ValueError(f"count must be 1 .. {self.episode_steps - self.agent_k} agent steps, got {count!r}")
        if self._c_loop() is None or self._draw is not None:  # a changing plant: one agent step at a time
            return [self.agent_step(gains) for _ in range(int(count))]
        self.gains = np.ascontiguousarray(gains, dtype=float)
        k0 = self.k
        return self._results(self._fly_c(int(count)), k0)

    # ------------------------------------------------------------------ the C flight loop
    def _view(self) -> AgentView | None:
        """The C gain law and end-of-step view (:mod:`quadgen.sim.engine.agent_view`) where the C flight loop flies,
        else None (the loop in Python calls every registry function through the backend)."""
        if self._c_loop() is None:
            return None
        if self._view_c is None:
            self._view_c = AgentView(self.backend, self.num_envs)
        return self._view_c

    def _bind_c(self, loop: CFlightLoop) -> None:
        """Bind the state, gains, P and reference table the C flight loop flies."""
        if not loop.bound_state(self.x, self.motors, self.ctrl):
            for name in ("x", "motors", "ctrl"):  # the loop updates the state in place
                a = getattr(self, name)
                if a.dtype != np.float64 or not a.flags.c_contiguous or not a.flags.writeable:
                    setattr(self, name, np.array(a, dtype=np.float64, order="C"))
            loop.bind_state(self.x, self.motors, self.ctrl)
        mismatch = self._step is not self.backend
        view = self._view_c
        known, address = view.last_gains if view is not None else (None, 0)
        loop.bind_vehicles(self.gains, self.backend.P, self._plant.P if mismatch else None,
                           address if known is self.gains else None)
        loop.bind_reference(self.ref_table)

    def _agent_step_c(self, loop: CFlightLoop) -> AgentStepResult:
        """One agent step in the C flight loop (one call per segment of disturbances, one where nothing is
        random) and its end-of-step view in one more call (:class:`quadgen.sim.engine.agent_view.AgentView`):
        what :meth:`_result` computes from the records, bit for bit, without the per-array Python."""
        self._bind_c(loop)
        view = self._view_c if self._view_c is not None else self._view()
        assert view is not None
        out, addresses = view.step_outputs()  # fresh arrays: AgentStepResult's fields
        noise_last, aux = loop.record_to(addresses[3], addresses[6], addresses[5])
        k_agent, segment = self.k_per_agent, self.disturbance.segment
        done = 0
        while done < k_agent:
            d, noise, lag = segment((self.k + 1) * self.dt, self.x, k_agent - done)
            loop.run(self.k, d, noise, lag, done, None, 0)
            self.k += d.shape[0]
            done += d.shape[0]
        self.agent_k += 1
        # The observation is measured at the start of the next controller step, with its noise.
        ref, ref_vs = loop.reference_row(self.k)
        view.observe_step(view.kind(self.observation), addresses[3], self._next_noise(), noise_last, ref, ref_vs,
                          aux, addresses)
        result = AgentStepResult(*out)
        if self.observation in layout.MEMORY_KINDS:
            self._remember(result.obs, result.obs_f32, np.ones((self.num_envs, 1)), first=False)
        return result

    def _c_loop(self) -> CFlightLoop | None:
        """The generated flight loop for this flight, None where the loop in Python flies it."""
        plant = self._plant if self._step is not self.backend else None
        if self.loop == "python" or not supports(self.backend, plant):
            return None
        if self._loop_c is None:
            self._loop_c = CFlightLoop(self.backend, self.num_envs, self.k_per_agent)
        return self._loop_c

    def _fly_c(self, count: int) -> Records:
        """``count`` agent steps in the C flight loop: one call per segment of disturbances."""
        loop = self._c_loop()
        assert loop is not None
        self._bind_c(loop)
        k_agent, total = self.k_per_agent, count * self.k_per_agent
        rec = loop.single if count == 1 else Records.empty(count, self.num_envs)
        # The noise each agent step's observation is measured with: the next agent step's first.
        self._next_noises = np.empty((count, self.num_envs, layout.N_STATE))
        done = 0
        while done < total:
            d, noise, lag = self.disturbance.segment((self.k + 1) * self.dt, self.x, total - done)
            m = d.shape[0]
            for j in range(-done % k_agent, m, k_agent):  # rows that start an agent step
                if done + j > 0:
                    self._next_noises[(done + j) // k_agent - 1] = noise[j]
            loop.run(self.k, d, noise, lag, done % k_agent, rec, done // k_agent)
            self.k += m
            done += m
        self.agent_k += count
        self._next_noises[count - 1] = self._next_noise()
        return rec

    def _results(self, rec: Records, k0: int) -> list[AgentStepResult]:
        """:meth:`_result` of every agent step recorded after controller step ``k0``, in one call of the
        generated view (observation, wrap, norm, reward; :class:`quadgen.sim.engine.agent_view.AgentView`)."""
        count = rec.sat.shape[0]
        view = self._view()
        assert view is not None
        ks = k0 + self.k_per_agent * np.arange(1, count + 1)
        # Each observation is measured at the start of the next step, with that step's noise.
        v = view.observe(view.kind(self.observation), 0.0, rec.x, self._next_noises, rec.noise, self.ref_table[ks],
                         rec.aux)
        if self.observation in layout.MEMORY_KINDS:    # the memory, one agent step after the other
            valid = np.ones((self.num_envs, 1))
            for r in range(count):
                self._remember(v["obs"][r], v["obs_f32"][r], valid, first=False)
        return [AgentStepResult(obs=v["obs"][r], e_eta=v["e_eta"][r], err_norm=v["err_norm"][r], x=rec.x[r],
                                ref=v["ref"][r], saturated=rec.sat[r], thrust=rec.thrust[r], reward=v["reward"][r],
                                obs_f32=v["obs_f32"][r], diverged=v["diverged"][r]) for r in range(count)]

    def _remember(self, obs: np.ndarray, obs_f32: np.ndarray, valid: np.ndarray, first: bool) -> None:
        """The observation's memory (an observation kind of layout.MEMORY_KINDS; the registry's
        ``observation_memory``, as the autopilot applies it): ``obs`` (N, 12), as the kind's observation
        function gave it, and its float32 copy become what the agent sees, the memory one step on.  The
        simulator's measurements stay within their envelope until a flight diverges, so the C paths pass
        ``valid`` 1."""
        flag = np.full((self.num_envs, 1), 1.0 if first else 0.0)
        obs_out, self.memory = self._call("observation_memory", self.memory, obs, valid, flag)
        obs[...] = obs_out
        obs_f32[...] = np.where(np.isfinite(obs_out), obs_out, 0.0)

    # ------------------------------------------------------------------ observation
    def _call(self, fn: str, *args: np.ndarray) -> tuple[np.ndarray, ...]:
        """Registry function ``fn`` on the backend for this flight's N vehicles (a prepared call: the
        same results as ``backend.call``)."""
        call = self._prepared.get(fn)
        if call is None:
            call = self._prepared[fn] = self.backend.prepared(fn, self.num_envs)
        return call(*args)

    def _next_noise(self) -> np.ndarray:
        """The sensors' noise at the start of the next controller step: what the agent's observation is
        measured with (the autopilot samples its observation there, in the step that runs the actor)."""
        return self.disturbance.peek_noise((self.k + 1) * self.dt, self.x)

    def _result(self, noise: np.ndarray, aux: np.ndarray, sat: np.ndarray, thrust: np.ndarray) -> AgentStepResult:
        """The agent-step result: ``noise`` is the last controller step's (its e_eta was measured with
        it); the observation is measured now, with the next step's noise (:meth:`_next_noise`)."""
        ref = np.empty((self.num_envs, layout.N_REF))
        ref[...] = self.ref_table[self.k]
        noise = np.array(noise)  # the peek may draw the next block over the view it came in
        now = self._next_noise()
        meas = self.x + now
        if self.k == 0:  # no controller step yet: the first e_eta is the observation's, on this noise
            noise = now
        first = np.full((self.num_envs, 1), 1.0 if self.k == 0 else 0.0)
        # The generated observation (quadgen/model/observation.py), as the autopilot computes it.
        obs, valid = self._call(f"observation_{self.observation}", meas, ref, aux[:, _E_ETA], first)
        i_e = layout.OBSERVATIONS[self.observation].index("e_phi")
        e_eta_meas = obs[:, i_e:i_e + 3].copy()
        # The controller's error uses the measured attitude; the reported error uses the true one.
        e_true = e_eta_meas + noise[:, _ETA]
        e_true[:, 2] = self._call("wrap_angle", e_true[:, 2:3])[0][:, 0]
        err = np.linalg.norm(e_true, axis=1)
        x = self.x.copy()
        obs_f32 = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
        if self.observation in layout.MEMORY_KINDS:
            obs = np.array(obs)
            self._remember(obs, obs_f32, valid, first=self.k == 0)
        return AgentStepResult(obs=obs, e_eta=e_eta_meas, err_norm=err, x=x, ref=ref, saturated=sat,
                               thrust=thrust, reward=self.backend.reward(err[:, None]).ravel(),  # eq (26), generated
                               obs_f32=obs_f32, diverged=~np.isfinite(err) | ~np.all(np.isfinite(x), axis=1))


def mismatch_backend(backend: Any, plant: PlantSpec | None) -> Any:
    """``backend`` itself when the plant has the controller's P, else a
    :class:`PlantMismatch` of it and a backend of the same kind bound to the plant's P
    (what a controller log wraps, so that it records the two-call step)."""
    if plant is None or np.array_equal(plant.params.to_vector(), np.asarray(backend.P)):
        return backend

    return PlantMismatch(backend, load_backend(backend.name, plant.params, threads=getattr(backend, "threads", 1),
                                               exact=getattr(backend, "exact", True)))
