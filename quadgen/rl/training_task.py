"""The training task of `quadgen train` (and of a sweep's trials): the batched environments, the
manual-gain baseline, the greedy flights that choose ``best.pt``, the warm start at a gains file.

The environment is the paper's (section 3: the gains of eq 22 tuned online, rewarded by eq 26 or a
squared error), on the C backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from quadgen.model import layout
from quadgen.rl.evaluate import actor_policy
from quadgen.sim.conditions.gains_file import action_for_gains, load_gains
from quadgen.sim.conditions.plant_params import plant_toml
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning import env as vec_env
from quadgen.sim.learning.env import make_flight
from quadgen.sim.learning.rewards import DEFAULT_REWARD, check_reward, step_error, step_reward
from quadgen.sim.scoring.metrics import rmse

__all__ = ["env_factory", "greedy_evaluator", "manual_baseline", "plant_toml_body", "rewarded_error",
           "selection_seeds",
           "warm_start_action"]


def warm_start_action(path: str | Path, params) -> list[float]:
    """``initial_action`` of a warm start at the gains file ``path`` (inverse of eq 22; ParamsError if unreachable)."""
    return action_for_gains(load_gains(path, params), params, str(path)).tolist()


def selection_seeds(scenario, count: int | None = None) -> list[int]:
    """Seeds of the greedy flights that choose best.pt: ``count`` of them (default 1 nominal, 3 otherwise)."""
    scen = get_scenario(scenario) if isinstance(scenario, str) else scenario
    n = count if count is not None else (1 if scen.is_nominal else 3)
    if n < 1:
        raise ValueError("at least one selection flight is needed")
    return [10_000 + i for i in range(n)]


def env_factory(params, scenario: str, reward: str, cfg, plant=None):
    """``n -> GainTuningVecEnv`` on the C backend; the paired reward's reference is the warm start (else manual);
    ``plant``: the simulated vehicle where it differs from the controller's model (a PlantSpec); the
    config's ``[randomize]`` table: what each vehicle draws per episode (empty: nothing)."""
    def factory(n: int) -> vec_env.GainTuningVecEnv:
        return vec_env.GainTuningVecEnv(num_envs=n, scenario=scenario, params=params, backend="c", reward=reward,
                                        reference_action=cfg.initial_action or None, plant=plant,
                                        randomize=getattr(cfg, "randomize", None) or None,
                                        observation=getattr(cfg, "observation", "paper"))

    return factory


def manual_baseline(params, scenario: str, num_envs: int, seed: int, reward: str = DEFAULT_REWARD,
                    reference_action: Sequence[float] | None = None, plant=None) -> tuple[float, float]:
    """Mean episode reward (of the env's ``reward``) and RMSE of the manual gains over seeded flights.

    ``reference_action``: the reference vehicles' fixed action of the paired reward (default 0, manual).
    """
    flight = make_flight(params, scenario, "paper", num_envs, "c", plant=plant)
    seeds = [seed * 1_000_003 + i for i in range(num_envs)]
    err = rewarded_error(reward, fly(flight, seeds, gains=params.gains.to_vector()))
    ref_err = [None] * len(err)
    if check_reward(reward).paired:
        n_ref = np.zeros(layout.N_TUNED) if not reference_action else np.asarray(reference_action, dtype=float)
        ref_err = list(rewarded_error(reward, fly(flight, seeds,
                                                  gains=flight.gains_for_action(np.tile(n_ref, (num_envs, 1))))))
    rewards = np.array([step_reward(reward, e, flight.backend, r)
                        for e, r in zip(err, ref_err, strict=True)])  # (T, N)
    return float(np.mean(rewards.sum(axis=0))), float(np.mean(rmse(err.T)))


def rewarded_error(reward: str, log) -> np.ndarray:
    """(T, N): the error of each agent step of a flight log that ``reward`` is of (||e_eta||, or the
    position error of the true state)."""
    return step_error(reward, log.agent_err, log.x[1:], log.ref[1:])


def greedy_evaluator(params, scenario: str, seeds: Sequence[int], plant=None, reward: str = DEFAULT_REWARD):
    """Scores = minus the RMSE of each greedy flight of the actor (noise-free actions, fixed seeds), of the
    error ``reward`` is of (||e_eta||, or the position error)."""
    seeds = list(seeds)
    flight = make_flight(params, scenario, "paper", len(seeds), "c", plant=plant)

    def score(actor) -> np.ndarray:
        was_training = actor.training
        actor.eval()
        try:
            log = fly(flight, seeds, policy=actor_policy(actor))
        finally:
            actor.train(was_training)
        return -np.asarray(rmse(rewarded_error(reward, log).T), dtype=float)

    return score


def plant_toml_body(plant) -> str:
    """A plant's record without its source line (two files of one vehicle compare equal)."""
    return plant_toml(plant).split("\n", 1)[1]
