"""The robustness matrix's flights: per-seed RMSE of ||e_eta|| for manual, static and the candidate.

One :class:`~quadgen.sim.engine.flight.BatchedFlight` per condition, trajectory and gain setting holds every
mismatch and seed of that group (vehicles ordered mismatch-major; each mismatch its own plant P, the
controller always the model's), flown by :func:`quadgen.sim.engine.runner.fly` exactly as ``quadgen
evaluate`` flies it: a cell's numbers are those of ``quadgen evaluate --scenario C --trajectory T
--plant-params M --seed S --seeds K`` (to 1e-12: the matrix's "none" rows take the two-call step).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.deploy.envelope import guard_arrays
from quadgen.model import layout
from quadgen.model.params import Params
from quadgen.rl.checkpoint import load_actor
from quadgen.rl.evaluate import actor_policy
from quadgen.rl.shipped import DEFAULT_AGENT
from quadgen.robustness.matrix import Matrix
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.plant_params import scaled_plant
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.metrics import rmse

__all__ = ["Candidate", "GroupResult", "fly_group", "load_candidate", "mismatch_plants", "run_matrix"]


@dataclass
class Candidate:
    """What the matrix calls the agent: a checkpoint's actor (through its run-time guard, as deployed,
    unless ``guard`` is None) or a gains file flown as fixed gains."""

    name: str
    path: Path
    actor: Any = None
    gains: np.ndarray | None = None
    guard: Mapping[str, np.ndarray] | None = None

    @property
    def kind(self) -> str:
        return "checkpoint" if self.actor is not None else "gains"


def load_candidate(spec: str | Path | None, params: Params, guard: bool = True) -> Candidate:
    """A checkpoint (default: the shipped default agent) or a gains TOML (a path ending in .toml),
    read and checked before anything flies."""
    path = Path(spec) if spec is not None else DEFAULT_AGENT
    if path.suffix.lower() == ".toml":
        return Candidate(name=path.name, path=path, gains=load_gains(path, params))
    actor = load_actor(path, obs_dim=layout.N_OBS, act_dim=layout.N_TUNED)
    arrays = None
    if guard:
        arrays = guard_arrays(path)
    return Candidate(name=path.name, path=path, actor=actor, guard=arrays)


@dataclass
class GroupResult:
    """Per-seed RMSE (mismatches x seeds) of one condition and trajectory, for each gain setting."""

    condition: str
    trajectory: str
    rmse: dict[str, np.ndarray]              # "manual", "static", "agent" -> (M, K)
    wall_s: dict[str, float] = field(default_factory=dict)


def mismatch_plants(params: Params, mismatches: Mapping[str, tuple[float, float]], seeds: int) -> np.ndarray:
    """The plant-parameter vectors P of a group's vehicles, (M * seeds, P) in :func:`fly_group`'s order
    (mismatch-major): each mismatch's vehicle (the model's mass and inertias times its two factors,
    :func:`~quadgen.sim.conditions.plant_params.scaled_plant`) once per seed; the controller keeps the model's."""
    rows = [np.tile(scaled_plant(params, m, i).params.to_vector(), (seeds, 1)) for m, i in mismatches.values()]
    return np.vstack(rows)


def fly_group(params: Params, condition: str, trajectory: str, matrix: Matrix, candidate: Candidate,
              static: np.ndarray, backend: str = "c") -> GroupResult:
    """The three batched flights of one condition and trajectory (every mismatch and seed in each)."""
    m, k = len(matrix.mismatches), len(matrix.seeds)
    flight = make_flight(params, condition, trajectory, m * k, backend)
    flight.set_plant(mismatch_plants(params, matrix.mismatches, k))
    seeds = [int(s) for s in matrix.seeds] * m
    settings: dict[str, dict[str, Any]] = {
        "manual": {"gains": params.gains.to_vector()}, "static": {"gains": static},
        "agent": ({"policy": actor_policy(candidate.actor), "guard": candidate.guard} if candidate.actor is not None
                  else {"gains": candidate.gains}),
    }
    out, walls = {}, {}
    for name, kwargs in settings.items():
        t0 = time.perf_counter()
        log = fly(flight, seeds, **kwargs)
        walls[name] = time.perf_counter() - t0
        # A diverged flight has no RMSE (quadgen.sim.engine.divergence): NaN, which the report marks and never averages.
        out[name] = np.where(log.diverged, np.nan, np.asarray(rmse(log.agent_err.T), dtype=float)).reshape(m, k)
    return GroupResult(condition=condition, trajectory=trajectory, rmse=out, wall_s=walls)


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """The actor on one thread: its 32 x 128 layers gain nothing from more, and on a loaded 2-core machine
    torch's thread pool waits for the other core (measured here: 2.9 ms per forward pass on 2 threads, 0.15
    ms on one)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def run_matrix(params: Params, matrix: Matrix, candidate: Candidate, static: np.ndarray, backend: str = "c",
               progress: Callable[[str], None] | None = None,
               done: Mapping[tuple[str, str], GroupResult] | None = None,
               on_group: Callable[[list[GroupResult]], None] | None = None) -> list[GroupResult]:
    """Every group of the matrix, condition-major; ``progress`` gets one line per group.

    ``done``: groups already flown, by (condition, trajectory) as the matrix names them (a resumed
    run, :mod:`quadgen.robustness.progress`), taken as they are; ``on_group`` gets the groups so far,
    in matrix order, after each group that was flown (to write the record)."""
    done = done or {}
    groups: list[GroupResult] = []
    total = len(matrix.conditions) * len(matrix.trajectories)
    t0 = time.perf_counter()
    with one_torch_thread():
        for condition in matrix.conditions:
            for trajectory in matrix.trajectories:
                kept = done.get((condition, trajectory))
                groups.append(kept if kept is not None else
                              fly_group(params, condition, trajectory, matrix, candidate, static, backend))
                if progress is not None:
                    g = groups[-1]
                    how = "from the record" if kept is not None else f"{sum(g.wall_s.values()):.1f} s"
                    progress(f"group {len(groups)}/{total}: {condition} x {trajectory} "
                             f"({how}, {time.perf_counter() - t0:.0f} s in all)")
                if kept is None and on_group is not None:
                    on_group(list(groups))
    return groups
