"""The gain-tuning task as reinforcement-learning environments (section 3, docs/spec.md section 5).

``GainTuningVecEnv`` flies N vehicles at once on the generated simulator (gymnasium.vector style,
next-step autoreset); ``GainTuningEnv`` is the single-vehicle gymnasium.Env registered as
``quadgen/GainTuning-v0``.  Observation S = [p, eta, e_p, e_eta] (12), action n in [-1, 1]^5 through
the gain law eq (22), reward eq (26) on ||e_eta|| at each agent step, 900 steps an episode.

An action with a NaN or infinite element is refused (ValueError, :func:`finite_action`): the generated
gain law would fly it as the manual gains (its fallback for the deployed autopilot), so a policy that
produced NaN would have trained and scored as if it had chosen n = 0.  A finite action outside [-1, 1]
is clipped (numpy.clip, the action space's bounds).

Both classes and the spaces (``OBS_SPACE``, ``ACT_SPACE``) are defined when first used, with gymnasium
imported then (:func:`quadgen.io.lazy.lazy_attributes`); :func:`make_flight`, :data:`REWARDS` and
:func:`step_reward` need no gymnasium.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from quadgen import register_envs
from quadgen.io.lazy import lazy_attributes
from quadgen.model import layout
from quadgen.model.params import Params, load_params
from quadgen.sim.conditions.plant_params import PlantSpec
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.engine.flight import BatchedFlight, observation_kind
from quadgen.sim.learning.randomize import DomainRandomizer, RandomizeConfig, randomize_from_dict
from quadgen.sim.learning.rewards import DEFAULT_REWARD, REWARD_KINDS, check_reward, step_error, step_reward
from quadgen.sim.reference.trajectories import get_trajectory

#: What this module defines on first access (PEP 562), with gymnasium imported then (:func:`_gymnasium_classes`):
#: the environments subclass gymnasium's, and the commands that never build one start without gymnasium.
LAZY = ("GainTuningVecEnv", "GainTuningEnv", "OBS_SPACE", "ACT_SPACE")


#: Rewards the vector environment offers: the names of quadgen.sim.learning.rewards.REWARD_KINDS (the paper's eq 26,
#: the squared error, the squared error paired with a reference vehicle's; the default DEFAULT_REWARD).
REWARDS: tuple[str, ...] = tuple(REWARD_KINDS)


def finite_action(action: Any, num_envs: int) -> np.ndarray:
    """``action`` as a float (num_envs, 5) array; ValueError naming the vehicles and elements that are not finite."""
    a = np.asarray(action, dtype=float).reshape(num_envs, layout.N_TUNED)
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        where = ", ".join(f"vehicle {i} {layout.TUNED_GAINS[j]} = {a[i, j]}" for i, j in bad[:3])
        raise ValueError(f"action not finite ({where}{', ...' if len(bad) > 3 else ''}): a NaN or infinite action "
                         "has no gains (eq 22); the environment refuses it rather than fly the manual gains")
    return a


def make_flight(params: Params | None, scenario: str | Any, trajectory: str | Any, num_envs: int,
                backend: str | Any, feedforward: bool = False, plant: Any = None,
                observation: str = "paper") -> BatchedFlight:
    """A BatchedFlight from names (or ready objects) of scenario, trajectory and backend
    (``feedforward``: fly the trajectory's velocity and acceleration too, as PX4 streams them;
    ``plant``: a :class:`quadgen.sim.conditions.plant_params.PlantSpec` or Params of a simulated vehicle that
    differs from the controller's model, None for the model itself)."""
    params = params or load_params()
    scen = get_scenario(scenario) if isinstance(scenario, str) else scenario
    traj = get_trajectory(trajectory, params.trajectory) if isinstance(trajectory, str) else trajectory
    be = load_backend(backend, params) if isinstance(backend, str) else backend
    plant_params = None
    if plant is not None:
        spec = plant if isinstance(plant, PlantSpec) else PlantSpec(params=plant)
        scen, plant_params = spec.scenario(scen), spec.params
    return BatchedFlight(params, traj, scen, num_envs, be, feedforward=feedforward, plant_params=plant_params,
                         observation=observation)


def _gymnasium_classes() -> dict[str, Any]:
    """Define the environments and their spaces: imports gymnasium, once, when one is first used.

    Named and placed as if written at the top of this module (``quadgen.sim.learning.env.GainTuningEnv``: the
    entry point gymnasium's registry names) by :func:`~quadgen.io.lazy.lazy_attributes`."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode, VectorEnv

    OBS_SPACE = gym.spaces.Box(-np.inf, np.inf, shape=(layout.N_OBS,), dtype=np.float32)
    ACT_SPACE = gym.spaces.Box(-1.0, 1.0, shape=(layout.N_TUNED,), dtype=np.float32)

    class GainTuningVecEnv(VectorEnv):
        """N vehicles, one episode each; vectorised reset/step with next-step autoreset."""

        metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

        def __init__(self, num_envs: int = 16, scenario: str | Any = "nominal", params: Params | None = None,
                     backend: str | Any = "c", trajectory: str | Any = "paper", seed: int | None = None,
                     reward: str = DEFAULT_REWARD, reference_action: Any = None, plant: Any = None,
                     randomize: Any = None, observation: str = "paper") -> None:
            """``reference_action`` (5 numbers, default 0 = the manual gains): the fixed action of the
            reference vehicles of ``reward="paired_squared_error"``; ``plant``: a
            :class:`quadgen.sim.conditions.plant_params.PlantSpec` of a simulated vehicle that differs from the model;
            ``randomize``: a ``[randomize]`` table or :class:`quadgen.sim.learning.randomize.RandomizeConfig`, the
            conditions each vehicle draws per episode (None or empty: none, the flights of before);
            ``observation``: the agent's observation kind (layout.OBSERVATIONS, quadgen/model/observation.py)."""
            kind = check_reward(reward)
            self.reward_kind = reward
            self.flight = make_flight(params, scenario, trajectory, num_envs, backend, plant=plant)
            self.randomizer: Any = None
            self.last_draw: Any = None
            if randomize:
                self._randomize(randomize, plant)
            self.reference: BatchedFlight | None = None
            if kind.paired:
                f = self.flight
                self.reference = make_flight(f.params, f.scenario, f.trajectory, num_envs, f.backend,
                                             plant=None if f.plant_P is None else plant)
                n_ref = np.zeros(layout.N_TUNED) if reference_action is None else np.asarray(reference_action, float)
                if n_ref.shape != (layout.N_TUNED,) or not np.all(np.abs(n_ref) <= 1.0):
                    raise ValueError(f"reference_action must be {layout.N_TUNED} numbers in [-1, 1], "
                                     f"got {reference_action!r}")
                self.reference_gains = self.reference.gains_for_action(np.tile(n_ref, (num_envs, 1)))
            self.flight.observation = observation_kind(observation)
            self.num_envs = int(num_envs)
            self.single_observation_space = OBS_SPACE
            self.single_action_space = ACT_SPACE
            self.observation_space = gym.vector.utils.batch_space(OBS_SPACE, self.num_envs)
            self.action_space = gym.vector.utils.batch_space(ACT_SPACE, self.num_envs)
            self._seed = 0 if seed is None else int(seed)
            self._episode = 0
            self._needs_reset = False
            self._ep_reward = np.zeros(self.num_envs)
            self._ep_sq_err = np.zeros(self.num_envs)

        def _randomize(self, randomize: Any, plant: Any) -> None:
            """Fly on the randomiser's scenario; every reset then draws each vehicle's conditions."""
            cfg = randomize if isinstance(randomize, RandomizeConfig) else randomize_from_dict(randomize)
            if not cfg.active:
                return
            if cfg.scenario is not None and isinstance(plant, PlantSpec):
                cfg = dataclasses.replace(cfg, scenario=plant.scenario(cfg.scenario))
            f = self.flight
            self.randomizer = DomainRandomizer(cfg, f.params, f.scenario, f.trajectory, f.plant_P,
                                               vehicle_motor_tau_s=f.vehicle_motor_tau_s)
            self.flight = BatchedFlight(f.params, f.trajectory, self.randomizer.scenario, f.num_envs, f.backend,
                                        feedforward=f.feedforward)
            self.flight.vehicle_motor_tau_s = f.vehicle_motor_tau_s   # the plant's motor, P set per draw

        def _seeds(self) -> list[int]:
            # vehicle i of episode e: a seed of its own, reproducible from the env seed
            base = self._seed * 1_000_003 + self._episode * self.num_envs
            return [base + i for i in range(self.num_envs)]

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            if seed is not None:
                self._seed, self._episode = int(seed), 0
            seeds = self._seeds()
            if self.randomizer is not None:  # this episode's conditions, the same for the reference vehicles
                if self.randomizer.config.conditions:   # what changes in this episode's flight
                    change = self.randomizer.condition(self._episode)
                    for f in (self.flight, self.reference):
                        if f is not None:
                            f.set_changes(change)
                self.last_draw = draw = self.randomizer.draw(seeds)
                res = self.randomizer.apply(self.flight, draw, seeds)
                if self.reference is not None:
                    self.randomizer.apply(self.reference, draw, seeds)
            else:
                res = self.flight.reset(seeds)
                if self.reference is not None:
                    self.reference.reset(seeds)  # same seeds: the same disturbance realisation
            self._episode += 1
            self._needs_reset = False
            self._ep_reward[:] = 0.0
            self._ep_sq_err[:] = 0.0
            return res.obs.astype(np.float32), {}

        def step(self, actions):
            if self._needs_reset:  # next-step autoreset: every vehicle ends together
                obs, _ = self.reset()
                zeros = np.zeros(self.num_envs)
                false = np.zeros(self.num_envs, dtype=bool)
                return obs, zeros, false, false, {}
            flight = self.flight
            res = flight.agent_step(flight.gains_for_action(finite_action(actions, self.num_envs), clip=True))
            err = step_error(self.reward_kind, res.err_norm, res.x, res.ref)   # ||e_eta||, or the position's
            if REWARD_KINDS[self.reward_kind].generated:
                reward = res.reward  # eq (26), generated: the flight computes it with the observation
            else:
                ref_err = None
                if self.reference is not None:
                    r = self.reference.agent_step(self.reference_gains)
                    ref_err = step_error(self.reward_kind, r.err_norm, r.x, r.ref)
                reward = step_reward(self.reward_kind, err, flight.backend, ref_err)
            self._ep_reward += reward
            self._ep_sq_err += err**2
            terminated = res.diverged  # the error norm or the true state not finite
            info: dict[str, Any] = {"err_norm": err}
            if flight.done or np.count_nonzero(terminated):
                self._needs_reset = True
                truncated = ~terminated
                info["episode_reward"] = self._ep_reward.copy()
                info["rmse"] = np.sqrt(self._ep_sq_err / max(flight.agent_k, 1))
            else:
                truncated = np.zeros(self.num_envs, dtype=bool)
            return res.obs_f32, reward, terminated, truncated, info

        def get_state(self) -> dict:
            """Seed and episode counter (enough to continue the same seed sequence after a resume)."""
            return {"seed": self._seed, "episode": self._episode}

        def set_state(self, state: dict) -> None:
            self._seed, self._episode = int(state["seed"]), int(state["episode"])
            self._needs_reset = True


    class GainTuningEnv(gym.Env):
        """Single-vehicle gymnasium environment ``quadgen/GainTuning-v0``."""

        metadata = {"render_modes": []}

        def __init__(self, scenario: str = "nominal", params: Params | None = None, backend: str = "c",
                     trajectory: str = "paper") -> None:
            self.flight = make_flight(params, scenario, trajectory, 1, backend)
            self.observation_space = OBS_SPACE
            self.action_space = ACT_SPACE
            self._seed = 0
            self._episode = 0

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            super().reset(seed=seed)
            if seed is not None:
                self._seed, self._episode = int(seed), 0
            res = self.flight.reset([self._seed * 1_000_003 + self._episode])
            self._episode += 1
            return res.obs[0].astype(np.float32), {}

        def step(self, action):
            action = np.clip(finite_action(action, 1), -1.0, 1.0)
            res = self.flight.agent_step(self.flight.gains_for_action(action))
            err = float(res.err_norm[0])
            terminated = bool(res.diverged[0])  # the error norm or the true state not finite
            reward = float(res.reward[0])  # eq (26), generated
            return res.obs_f32[0], reward, terminated, self.flight.done, {"err_norm": err}

    register_envs()
    return {"GainTuningVecEnv": GainTuningVecEnv, "GainTuningEnv": GainTuningEnv,
            "OBS_SPACE": OBS_SPACE, "ACT_SPACE": ACT_SPACE}


#: The environments and spaces of :data:`LAZY` (PEP 562): defined, with gymnasium imported, on first access.
__getattr__ = lazy_attributes(__name__, LAZY, _gymnasium_classes)


def register() -> None:
    """Register ``quadgen/GainTuning-v0`` with gymnasium (idempotent; see :func:`quadgen.register_envs`)."""
    register_envs()
