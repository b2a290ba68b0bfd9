"""The batched, per-vehicle-seeded disturbance process the simulator runs (docs/spec.md section 7).

:class:`DisturbanceProcess` turns a scenario (:class:`~quadgen.sim.conditions.scenario_config.ScenarioConfig`)
into, at each controller step, the plant disturbance ``d`` (N, 13) (layout.DIST), the measurement
noise (N, 12) (layout.STATE, added to the true state) and the motor-lag factor (N, 1) that
``closed_loop_step`` takes (eq M2 of the motor law, :func:`quadgen.model.motor.motor_lag_factor`);
the disturbance blocks themselves are in :mod:`quadgen.sim.conditions.disturbances`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np

from quadgen.model import layout
from quadgen.model.motor import motor_lag_factor
from quadgen.sim.conditions import disturbances as dist
from quadgen.sim.conditions.scenario_config import FACTORS, EpisodeOverrides, ScenarioConfig, ScenarioError
from quadgen.sim.conditions.scenarios import get_scenario

__all__ = ["DisturbanceProcess"]

#: Index of each randomisation factor in the per-vehicle episode draws.
_FACTOR: Final[dict[str, int]] = {name: i for i, name in enumerate(FACTORS)}
_N_UNIFORM: Final[int] = 16      # uniform draws per vehicle and episode (index 15: wind heading)
_HEADING: Final[int] = 15
_N_NORMAL: Final[int] = 8        # normal draws per vehicle and episode: GPS bias (3), Dryden state (5)
#: Per-step random streams of each vehicle (generator key, normals per controller step).  Each part
#: has its own generator, so switching one part on or off leaves the others' realisations alone.
_STREAMS: Final[dict[str, tuple[int, int]]] = {"dryden": (2, 5), "sensor": (3, 12), "gps": (4, 3)}
_EPISODE_KEY: Final[int] = 1


def _seed_sequences(rng_seeds: Sequence[int] | int | None, n: int) -> list[np.random.SeedSequence]:
    if rng_seeds is None:
        return np.random.SeedSequence().spawn(n)
    if isinstance(rng_seeds, (int, np.integer)) and not isinstance(rng_seeds, bool):
        return np.random.SeedSequence(int(rng_seeds)).spawn(n)
    seeds = list(rng_seeds)
    if len(seeds) != n:
        raise ScenarioError(f"expected {n} per-vehicle seeds, got {len(seeds)}")
    out = []
    for s in seeds:
        if isinstance(s, np.random.SeedSequence):
            out.append(s)
        elif isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0:
            out.append(np.random.SeedSequence(int(s)))
        else:
            raise ScenarioError(f"per-vehicle seeds must be non-negative integers, got {s!r}")
    return out


def _child(ss: np.random.SeedSequence, k: int) -> np.random.Generator:
    """Generator k of a vehicle, a pure function of its seed (unlike SeedSequence.spawn, stateless)."""
    child = np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (k,), pool_size=ss.pool_size)
    return np.random.Generator(np.random.PCG64(child))


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class DisturbanceProcess:
    """Disturbances of N vehicles at each controller step, each vehicle with its own random stream.

    ``step(t, altitude, airspeed) -> (d (N, 9), noise (N, 12), lag (N, 1))``:

    - ``t`` the flight time (s) of this controller step (gust timing);
    - ``altitude`` (N,) the height above ground ``-z`` (m) for the Dryden length scales;
    - ``airspeed`` (N,) the speed relative to the mean air, ``|v - mean_wind_ned|`` (m/s), for the
      Dryden time scales (:attr:`mean_wind_ned` gives the mean wind of each vehicle);
    - ``d`` the plant disturbance (layout.DIST), ``noise`` the measurement noise (layout.STATE) to
      add to the true state, ``lag`` the motor-lag factor of eq (M2) (1 = no lag) of the motor time
      constant: the scenario's ``motor_tau_s``, or where it sets none ``vehicle_motor_tau_s`` (the
      flown vehicle's ``[vehicle] motor_tau_s``), times the scenario's ``randomize`` factor, or an
      episode's per-vehicle override.

    :meth:`step_state` takes the true state (N, 12) instead and derives both.  ``rng_seeds``: one
    non-negative integer per vehicle (an int seeds all through ``SeedSequence(int).spawn(N)``;
    None draws fresh entropy).

    The returned arrays are read-only views into internal buffers, valid until the next call: copy
    them to keep them.  Call ``step`` once per controller step, in order; :meth:`reset` starts an
    episode (all vehicles together).  :meth:`get_state` / :meth:`set_state` checkpoint everything
    (generator states included) so that a restored process continues bit for bit.

    Randomness.  Vehicle i owns generators derived from its seed alone: one per random part
    (turbulence 5, sensor noise 12, GPS walk 3 standard normals per controller step) and one for the
    per-episode draws (randomisation factors, wind heading, GPS bias, initial turbulence state).  So
    vehicle i's disturbances depend only on its seed, the scenario, ``dt``, ``block_steps`` and its
    own altitude and airspeed, not on N or on the other vehicles, and switching one part on or off
    leaves the realisations of the others.  ``reset()`` without seeds continues the streams (a new
    episode); ``reset(seeds)`` restarts them.

    Speed.  The per-step draws are made per vehicle in chunks of many steps; the disturbances are
    computed ``block_steps`` controller steps at a time, vectorised over time and vehicles (the Dryden
    filters by a doubling scan), so ``step`` is an index into precomputed arrays.  The turbulence
    length scales and intensities are held over a block, taken from the altitude and airspeed
    passed at its first step (``block_steps`` = 40 is 0.1 s at 400 Hz; the turbulence itself is exact
    at every step).  A scenario with nothing time-varying (nominal, drag_gyro, motor_lag) returns
    constant arrays and makes no draw at all.
    """

    def __init__(self, scenario: ScenarioConfig | str, num_envs: int, dt: float,
                 rng_seeds: Sequence[int] | int | None = None, block_steps: int = 40,
                 vehicle_motor_tau_s: float = 0.0) -> None:
        self.scenario = get_scenario(scenario)
        #: The motor time constant flown (s): the scenario's, else the vehicle's.
        self.motor_tau_s = float(self.scenario.motor_tau_s if self.scenario.motor_tau_s is not None
                                 else vehicle_motor_tau_s)
        if not (math.isfinite(self.motor_tau_s) and self.motor_tau_s >= 0):
            raise ScenarioError(f"motor time constant must be finite and >= 0, got {vehicle_motor_tau_s!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ScenarioError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ScenarioError(f"dt must be a positive number, got {dt!r}")
        if isinstance(block_steps, bool) or not isinstance(block_steps, (int, np.integer)) or block_steps < 1:
            raise ScenarioError(f"block_steps must be a positive integer, got {block_steps!r}")
        cfg = self.scenario
        self.num_envs = n = int(num_envs)
        self.dt = float(dt)
        self.block_steps = k = int(block_steps)
        self._random = cfg.is_random
        self._wind_varies = cfg.turbulence or (cfg.gust and len(cfg.gusts) > 0)
        self._constant = not (self._random or self._wind_varies)
        self._needs_rng = self._random or (cfg.randomize > 0) or cfg.random_wind_heading
        self._d_const = np.zeros((n, layout.N_DIST))
        self._lag = np.ones((n, 1))
        self._tau = np.zeros(n)
        self._mean_wind = np.zeros((n, 3))
        self._d_const_ro = _readonly(self._d_const)
        self._lag_ro = _readonly(self._lag)
        self._noise_zero_ro = _readonly(np.zeros((n, layout.N_STATE)))
        self._constant_segment = (self._d_const_ro[:0], self._noise_zero_ro[:0])  # see segment()
        self._std12 = dist.sensor_noise_std(cfg.pos_noise, cfg.vel_noise, cfg.att_noise, cfg.rate_noise)
        if not self._constant:
            self._d_block = np.zeros((k, n, layout.N_DIST))
            self._noise_block = np.zeros((k, n, layout.N_STATE))
            self._d_ro = _readonly(self._d_block)
            self._noise_ro = _readonly(self._noise_block)
            self._offsets = np.arange(k) * self.dt
            self._dryden = dist.DrydenTurbulence(n, self.dt, cfg.min_airspeed, cfg.min_altitude)
            self._gps = dist.GpsError(n, self.dt, cfg.gps_bias_std, cfg.gps_walk, cfg.gps_origin_at_arming)
            self._gusts = dist.GustField(cfg.gusts if cfg.gust else (), n)
            # Chunk of per-step draws: many blocks for few vehicles, at most ~32k vehicle-steps.
            blocks = max(1, min(50, 32768 // (n * k)))
            self._chunk_steps = blocks * k
        else:
            self._chunk_steps = 0
        self._streams = [name for name, on in (("dryden", cfg.turbulence), ("sensor", cfg.sensor_noise),
                                               ("gps", cfg.gps)) if on]
        # Draws stored (steps, vehicles, columns) so that a block is a contiguous slice.
        self._buf = {name: np.empty((self._chunk_steps, n, _STREAMS[name][1])) for name in self._streams}
        self._tmp = {name: np.empty((self._chunk_steps, _STREAMS[name][1])) for name in self._streams}
        self._j = k
        self._pos = 0
        self._chunk_states: dict[str, list[dict[str, Any]]] | None = None
        self._episode_u = np.zeros((n, _N_UNIFORM))
        self._episode_n = np.zeros((n, _N_NORMAL))
        self._overrides: EpisodeOverrides | None = None
        self._seeds = _seed_sequences(rng_seeds, n)
        self._make_generators()
        self.reset()

    # -- seeding ------------------------------------------------------------------------------

    def _make_generators(self) -> None:
        # A scenario that never draws (nominal, drag_gyro, ...) builds no generator at all.
        self._episode_rngs = [_child(ss, _EPISODE_KEY) for ss in self._seeds] if self._needs_rng else []
        self._step_rngs = {name: [_child(ss, _STREAMS[name][0]) for ss in self._seeds]
                           for name in self._streams}
        self._pos = self._chunk_steps     # no chunk loaded
        self._chunk_states = None

    def reset(self, seeds: Sequence[int] | int | None = None, overrides: EpisodeOverrides | None = None) -> None:
        """Start an episode for all vehicles; with ``seeds`` (per vehicle), restart their streams; with
        ``overrides``, this episode's per-vehicle magnitudes (:class:`EpisodeOverrides`)."""
        self._overrides = overrides.checked(self.num_envs) if overrides is not None else None
        if seeds is not None:
            self._seeds = _seed_sequences(seeds, self.num_envs)
            self._make_generators()
        n = self.num_envs
        if self._needs_rng:
            for i in range(n):
                self._episode_u[i] = self._episode_rngs[i].random(_N_UNIFORM)
                self._episode_n[i] = self._episode_rngs[i].standard_normal(_N_NORMAL)
        self._apply_episode()
        if not self._constant:
            self._dryden.reset(self._episode_n[:, 3:8])
            self._gps.reset(self._episode_n[:, 0:3], self._factor("gps"))
        self._j = self.block_steps

    def _factor(self, name: str) -> np.ndarray:
        if self._overrides is not None and name in self._overrides.factors:
            return self._overrides.factors[name]
        r = self.scenario.randomize
        if r == 0.0:
            return np.ones(self.num_envs)
        return 1.0 + r * (2.0 * self._episode_u[:, _FACTOR[name]] - 1.0)

    def _apply_episode(self) -> None:
        """Per-vehicle constants of this episode from the episode draws."""
        cfg, n, over = self.scenario, self.num_envs, self._overrides
        heading = (2.0 * math.pi * self._episode_u[:, _HEADING] if cfg.random_wind_heading
                   else np.zeros(n))
        if over is not None and over.wind_heading_rad is not None:
            heading = over.wind_heading_rad
        c, s = np.cos(heading), np.sin(heading)
        d = self._d_const
        d[:] = 0.0
        if over is not None and over.mean_wind_ned is not None:
            self._mean_wind = over.mean_wind_ned.copy()
        elif cfg.mean_wind:
            w = np.asarray(cfg.mean_wind_ned) * self._factor("mean_wind")[:, None]
            self._mean_wind = np.stack([c * w[:, 0] - s * w[:, 1], s * w[:, 0] + c * w[:, 1], w[:, 2]], axis=1)
        else:
            self._mean_wind = np.zeros((n, 3))
        d[:, 0:3] = self._mean_wind
        if cfg.drag:
            d[:, 3] = cfg.drag_xy * self._factor("drag_xy")
            d[:, 4] = cfg.drag_z * self._factor("drag_z")
        if cfg.gyro:
            d[:, 5] = cfg.rotor_inertia * self._factor("rotor_inertia")
        if cfg.external_force:
            d[:, 6:9] = np.asarray(cfg.external_force_ned) * self._factor("external_force")[:, None]
        if over is not None and over.motor_tau_s is not None:
            self._tau = np.broadcast_to(np.asarray(over.motor_tau_s, dtype=float), (n,)).copy()
        else:
            self._tau = self.motor_tau_s * self._factor("motor_tau_s")
        self.set_motor_tau(self._tau)
        if self._constant:
            return
        # Turbulence axes follow the mean wind (MIL-F-8785C); without mean wind, the heading offset.
        horiz = np.hypot(self._mean_wind[:, 0], self._mean_wind[:, 1])
        self._turb_heading = np.where(horiz > 0, np.arctan2(self._mean_wind[:, 1], self._mean_wind[:, 0]),
                                      heading)
        self._w20 = cfg.w20 * self._factor("w20")
        self._gusts.set_vehicles(self._factor("gust"), heading)
        self._noise_std = self._std12[None, :] * self._factor("sensor")[:, None]
        self._d_block[:] = d[None, :, :]
        self._noise_block[:] = 0.0
        self._gm = np.zeros((self.num_envs, 6))  # Gauss-Markov state of the position/velocity error
        self._gm_started = False  # the first draw of an episode starts it in its stationary law

    # -- stepping -----------------------------------------------------------------------------

    @property
    def mean_wind_ned(self) -> np.ndarray:
        """Mean wind of each vehicle this episode (N, 3), NED, m/s (a copy)."""
        return self._mean_wind.copy()

    @property
    def gps_bias(self) -> np.ndarray:
        """Constant GPS bias of each vehicle this episode (N, 3), NED, m (a copy; zeros without GPS error).

        With ``gps_origin_at_arming`` it shifts the flight in true coordinates only and the
        controller never sees it."""
        if self._constant or not self.scenario.gps:
            return np.zeros((self.num_envs, 3))
        return self._gps.bias.copy()

    @property
    def lag(self) -> np.ndarray:
        """Motor-lag factor (N, 1) of this episode (read-only)."""
        return self._lag_ro

    @property
    def episode_motor_tau_s(self) -> np.ndarray:
        """Each vehicle's motor time constant this episode (N,), s (a copy)."""
        return np.array(self._tau, dtype=float)

    def set_motor_tau(self, tau_s: np.ndarray) -> None:
        """A new motor time constant for each vehicle (N,), s, from the next step on (a condition that
        changes during the flight, quadgen/sim/conditions/changes.py); the lag factor in place, so the
        views handed out see it."""
        tau = np.broadcast_to(np.asarray(tau_s, dtype=float), (self.num_envs,))
        self._lag[:] = motor_lag_factor(self.dt, tau)[:, None]

    def set_motor_loss(self, loss: np.ndarray) -> None:
        """Each vehicle's share of each motor's thrust lost (N, 4) (layout.MOTOR_LOSS), from the next step
        on (a condition that changes during the flight); in place, so the views handed out see it.  A new
        episode starts with healthy motors."""
        loss = np.broadcast_to(np.asarray(loss, dtype=float), (self.num_envs, layout.N_MOTORS))
        cols = slice(layout.DIST.index(layout.MOTOR_LOSS[0]), layout.DIST.index(layout.MOTOR_LOSS[-1]) + 1)
        self._d_const[:, cols] = loss
        if not self._constant:
            self._d_block[:, :, cols] = loss[None, :, :]

    def set_mean_wind(self, mean_ned: np.ndarray) -> None:
        """A new mean wind for each vehicle (N, 3), NED, m/s, from the next step on (a condition that
        changes during the flight): the steps already drawn carry it too, the turbulence and the gusts
        stay as drawn (their axes follow the episode's first mean wind), and the airspeed the Dryden
        scales are taken from is relative to the new one."""
        mean = np.array(np.broadcast_to(np.asarray(mean_ned, dtype=float), (self.num_envs, 3)))
        delta = mean - self._mean_wind
        self._mean_wind = mean
        self._d_const[:, 0:3] = mean
        if not self._constant:
            self._d_block[:, :, 0:3] += delta[None, :, :]

    def step(self, t: float, altitude: np.ndarray, airspeed: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Disturbance, measurement noise and motor lag for the controller step at time ``t``."""
        if self._constant:
            return self._d_const_ro, self._noise_zero_ro, self._lag_ro
        j = self._j
        if j >= self.block_steps:
            self._refresh(float(t), altitude, airspeed)
            j = 0
        self._j = j + 1
        return self._d_ro[j], self._noise_ro[j], self._lag_ro

    def segment(self, t: float, x: np.ndarray, max_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next ``m`` controller steps at once (1 <= m <= ``max_steps``): ``(d (m, N, 9), noise (m, N, 12),
        lag (N, 1))``, row j what the j-th of m calls of :meth:`step_state` would return, bit for bit.

        ``t`` is the time of the first of these steps and ``x`` (N, 12) the true state before it: a
        block of disturbances starting there takes its Dryden scales from it, as :meth:`step_state`
        does (the state at later steps is never needed: a segment ends where the block ends).  A
        scenario with nothing time-varying returns its constants for all ``max_steps`` (a stride-0 view
        over time).  Read-only views, valid until the next call; the flight loop of
        :class:`quadgen.sim.engine.flight.BatchedFlight` takes the whole segment to C in one call."""
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ScenarioError(f"max_steps must be a positive integer, got {max_steps!r}")
        if self._constant:
            m = int(max_steps)
            if self._constant_segment[0].shape[0] != m:  # stride-0 views over time, kept for the next call
                self._constant_segment = (np.broadcast_to(self._d_const_ro, (m,) + self._d_const.shape),
                                          np.broadcast_to(self._noise_zero_ro, (m,) + self._noise_zero_ro.shape))
            return (*self._constant_segment, self._lag_ro)
        j = self._j
        if j >= self.block_steps:
            if self.scenario.turbulence:
                x = np.asarray(x, dtype=float)
                rel = x[:, 3:6] - self._mean_wind
                self._refresh(float(t), -x[:, 2], np.sqrt(np.einsum("ij,ij->i", rel, rel)))
            else:
                self._refresh(float(t), 0.0, 0.0)
            j = 0
        m = min(int(max_steps), self.block_steps - j)
        self._j = j + m
        return self._d_ro[j:j + m], self._noise_ro[j:j + m], self._lag_ro

    def peek_noise(self, t: float, x: np.ndarray) -> np.ndarray:
        """The measurement noise (N, 12) the next :meth:`step` / :meth:`segment` at time ``t`` will
        return, without consuming it: what the sensors read *now*, at the start of that step (the
        agent's observation is sampled there, as the autopilot samples it).  ``x`` is the true state
        before that step.  Where the next step starts a new block, the block is drawn now, from the
        same ``t`` and ``x`` the step would use, so the flight is unchanged.  A read-only view."""
        if self._constant:
            return self._noise_zero_ro
        if self._j >= self.block_steps:
            if self.scenario.turbulence:
                x = np.asarray(x, dtype=float)
                rel = x[:, 3:6] - self._mean_wind
                self._refresh(float(t), -x[:, 2], np.sqrt(np.einsum("ij,ij->i", rel, rel)))
            else:
                self._refresh(float(t), 0.0, 0.0)
            self._j = 0
        return self._noise_ro[self._j]

    def step_state(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`step` with the altitude ``-z`` and the airspeed ``|v - mean wind|`` taken from the
        true plant state ``x`` (N, 12) (layout.STATE)."""
        if self._constant or not self.scenario.turbulence:
            return self.step(t, 0.0, 0.0)
        x = np.asarray(x, dtype=float)
        rel = x[:, 3:6] - self._mean_wind
        return self.step(t, -x[:, 2], np.sqrt(np.einsum("ij,ij->i", rel, rel)))

    def _fill_chunk(self) -> None:
        self._chunk_states = {name: [g.bit_generator.state for g in gens]
                              for name, gens in self._step_rngs.items()}
        for name, gens in self._step_rngs.items():
            buf, tmp = self._buf[name], self._tmp[name]
            for i, g in enumerate(gens):
                g.standard_normal(out=tmp)
                buf[:, i, :] = tmp
        self._pos = 0

    def _refresh(self, t: float, altitude: np.ndarray, airspeed: np.ndarray) -> None:
        cfg, k = self.scenario, self.block_steps
        if self._random:
            if self._pos + k > self._chunk_steps:
                self._fill_chunk()
            lo, hi = self._pos, self._pos + k
            self._pos = hi
        if self._wind_varies:
            wind = self._d_block[:, :, 0:3]
            if cfg.turbulence:
                alt = np.asarray(altitude, dtype=float)
                spd = np.asarray(airspeed, dtype=float)
                if alt.shape != (self.num_envs,) or spd.shape != (self.num_envs,):
                    alt = np.broadcast_to(alt, (self.num_envs,))
                    spd = np.broadcast_to(spd, (self.num_envs,))
                turb = self._dryden.run(alt, spd, self._w20, self._buf["dryden"][lo:hi], self._turb_heading)
                np.add(turb, self._mean_wind, out=wind)
            else:
                wind[...] = self._mean_wind
            self._gusts.add_to(t + self._offsets, wind)
        if cfg.sensor_noise:
            np.multiply(self._buf["sensor"][lo:hi], self._noise_std, out=self._noise_block)
            # Position/velocity estimate errors: first-order Gauss-Markov with the same standard
            # deviation, e_j = a e_(j-1) + sqrt(1 - a^2) sigma xi_j (attitude and rates stay white).
            a = math.exp(-self.dt / cfg.estimate_corr_s)
            b = math.sqrt(1.0 - a * a)
            gm, blk = self._gm, self._noise_block
            j0 = 0
            if not self._gm_started:
                gm[:] = blk[0, :, 0:6]
                self._gm_started, j0 = True, 1
            for j in range(j0, blk.shape[0]):
                gm *= a
                gm += b * blk[j, :, 0:6]
                blk[j, :, 0:6] = gm
        if cfg.gps:
            err = self._gps.run(self._buf["gps"][lo:hi])
            if cfg.sensor_noise:
                self._noise_block[:, :, 0:3] += err
            else:
                self._noise_block[:, :, 0:3] = err

    # -- checkpointing ------------------------------------------------------------------------

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue exactly where this process is (picklable, copies)."""
        state: dict[str, Any] = {
            "version": 1,
            "scenario": self.scenario.name,
            "num_envs": self.num_envs,
            "dt": self.dt,
            "block_steps": self.block_steps,
            "j": self._j,
            "pos": self._pos,
            "episode_u": self._episode_u.copy(),
            "episode_n": self._episode_n.copy(),
            "episode_rngs": [g.bit_generator.state for g in self._episode_rngs],
            "overrides": None if self._overrides is None else {
                "factors": {k: v.copy() for k, v in self._overrides.factors.items()},
                "mean_wind_ned": self._overrides.mean_wind_ned, "wind_heading_rad": self._overrides.wind_heading_rad,
                "motor_tau_s": self._overrides.motor_tau_s},
            "chunk_loaded": self._chunk_states is not None,
            "step_rngs": (self._chunk_states if self._chunk_states is not None
                          else {name: [g.bit_generator.state for g in gens]
                                for name, gens in self._step_rngs.items()}),
        }
        if not self._constant:
            state.update(
                dryden=self._dryden.get_state(), gps_bias=self._gps.bias.copy(),
                gps_position=self._gps.position.copy(), gps_scale=self._gps.scale.copy(),
                d_block=self._d_block.copy(), noise_block=self._noise_block.copy(), gm=self._gm.copy(),
                gm_started=self._gm_started,
            )
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` of a process built with the same arguments."""
        for key in ("num_envs", "dt", "block_steps"):
            if state.get(key) != getattr(self, key):
                raise ScenarioError(f"state has {key} = {state.get(key)!r}, this process {getattr(self, key)!r}")
        if state.get("scenario") != self.scenario.name:
            raise ScenarioError(f"state is of scenario {state.get('scenario')!r}, not {self.scenario.name!r}")
        for g, s in zip(self._episode_rngs, state["episode_rngs"], strict=True):
            g.bit_generator.state = s
        if sorted(state["step_rngs"]) != sorted(self._step_rngs):
            raise ScenarioError("state has other random streams than this process")
        for name, gens in self._step_rngs.items():
            for g, s in zip(gens, state["step_rngs"][name], strict=True):
                g.bit_generator.state = s
        self._episode_u = np.array(state["episode_u"], dtype=float)
        self._episode_n = np.array(state["episode_n"], dtype=float)
        over = state.get("overrides")
        self._overrides = None if over is None else EpisodeOverrides(**over).checked(self.num_envs)
        self._apply_episode()
        self._chunk_states = None
        if state["chunk_loaded"]:
            self._fill_chunk()          # regenerates the same chunk from its starting states
        self._pos = int(state["pos"])
        self._j = int(state["j"])
        if not self._constant:
            self._dryden.set_state(state["dryden"])
            self._gps.bias = np.array(state["gps_bias"], dtype=float)
            self._gps.position = np.array(state["gps_position"], dtype=float)
            self._gps.scale = np.array(state["gps_scale"], dtype=float)
            self._d_block[:] = state["d_block"]
            self._noise_block[:] = state["noise_block"]
            self._gm = np.array(state["gm"], dtype=float)
            self._gm_started = bool(state["gm_started"])
