"""Greedy flights of many actors in one batched flight on the C backend (learning curves, recipe search).

K actors (e.g. the snapshots of one training run) x S seeds are K*S vehicles of one
:class:`~quadgen.sim.engine.flight.BatchedFlight`; at every agent step each actor computes the actions of its
own S vehicles (eqs 24-25 as :func:`quadgen.rl.networks.actor_forward_numpy`, float32, as batched
matrix products).  One flight of 120 vehicles costs about what one of a single vehicle costs, because
the simulator's time goes into the per-step Python, not the vehicles.  The raw policy flies (no
run-time guard: a snapshot has no measured training envelope); the RMSE of ||e_eta|| is per flight.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from quadgen.model import layout
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.metrics import rmse

_KEYS = ("obs_mean", "obs_scale", "W1", "b1", "W2", "b2", "W3", "b3")


class StackedPolicy:
    """``K`` actors' arrays (:meth:`Actor.export_arrays`), each acting for ``per_actor`` consecutive vehicles."""

    def __init__(self, actors: Sequence[dict[str, np.ndarray]], per_actor: int, observation: str | None = None) -> None:
        if not actors:
            raise ValueError("no actors to fly")
        self.k, self.per_actor = len(actors), int(per_actor)
        stacked = {key: np.stack([np.asarray(a[key], dtype=np.float32) for a in actors]) for key in _KEYS}
        self.mean, self.scale = stacked["obs_mean"][:, None, :], stacked["obs_scale"][:, None, :]
        self.w = [np.ascontiguousarray(stacked[f"W{i}"].transpose(0, 2, 1)) for i in (1, 2, 3)]  # (K, in, out)
        self.b = [stacked[f"b{i}"][:, None, :] for i in (1, 2, 3)]
        if observation is not None:  # fly() gives a policy with an observation kind that kind's observation
            self.observation = observation

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = (np.asarray(obs, dtype=np.float32).reshape(self.k, self.per_actor, -1) - self.mean) * self.scale
        h = np.tanh(np.matmul(x, self.w[0]) + self.b[0])
        h = np.tanh(np.matmul(h, self.w[1]) + self.b[1])
        out = np.clip(np.tanh(np.matmul(h, self.w[2]) + self.b[2]), -1.0, 1.0)
        return out.reshape(self.k * self.per_actor, -1).astype(np.float64)


def greedy_rmse(actors: Sequence[dict[str, np.ndarray]], params: Any, scenario: Any = "nominal",
                seeds: Sequence[int] = (0,), trajectory: Any = "paper", observation: str | None = None,
                max_vehicles: int = 256) -> np.ndarray:
    """RMSE of ||e_eta|| (rad) of every actor's greedy flight on every seed: an array ``(K, S)``.

    Flown in batches of at most ``max_vehicles`` vehicles (whole actors per batch)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("no evaluation seeds")
    per_batch = max(1, max_vehicles // len(seeds))
    out = np.empty((len(actors), len(seeds)))
    for start in range(0, len(actors), per_batch):
        chunk = list(actors[start:start + per_batch])
        flight = make_flight(params, scenario, trajectory, len(chunk) * len(seeds), "c")
        log = fly(flight, seeds * len(chunk), policy=StackedPolicy(chunk, len(seeds), observation))
        out[start:start + len(chunk)] = np.asarray(rmse(log.agent_err.T), dtype=float).reshape(len(chunk), -1)
    return out


def fixed_gains_rmse(gains: np.ndarray, params: Any, scenario: Any = "nominal", seeds: Sequence[int] = (0,),
                     trajectory: Any = "paper") -> np.ndarray:
    """RMSE of ||e_eta|| (rad) of fixed ``gains`` (layout.GAINS) on every seed ``(S,)``: manual, static."""
    seeds = [int(s) for s in seeds]
    gains = np.asarray(gains, dtype=float).reshape(layout.N_GAINS)
    flight = make_flight(params, scenario, trajectory, len(seeds), "c")
    return np.asarray(rmse(fly(flight, seeds, gains=gains).agent_err.T), dtype=float).reshape(len(seeds))
