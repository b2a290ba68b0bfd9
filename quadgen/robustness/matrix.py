"""What the robustness matrix holds: conditions, trajectories, vehicle mismatches and seeds.

- Conditions: shipped scenario files (``quadgen/data/scenarios``), any scenario name or file works.
- Trajectories: named trajectories (``quadgen.sim.reference.trajectories.get_trajectory``): the paper's task and
  one of each smooth family (its ``representative`` in ``quadgen.sim.reference.trajectory_families.REGISTRY``):
  the circle with yaw following the path, a figure-eight, a random waypoint path.
- Mismatches: the simulated vehicle against the controller's model, as factors on its mass and on
  its three inertias (:func:`quadgen.sim.conditions.plant_params.scaled_plant`).
- Seeds: ``SEED_BASE + i``, the same for every cell (paired: manual, static and the agent fly the same
  disturbance realisations seed by seed).  They are disjoint from the seeds used elsewhere:

  ============================  ==================================================================
  where                         seeds
  ============================  ==================================================================
  training episodes             ``s * 1_000_003 + e * num_envs + i`` for config seed s, episode e
                                (quadgen/sim/learning/env.py): below 4e9 for every s < 3999 (a run of fewer
                                than 1_000_003 vehicle-episodes, i.e. 0.9e9 agent steps)
  manual baseline of training   ``s * 1_000_003 + i`` (quadgen/rl/train_cli.py)
  selection of best.pt          ``10_000 + i`` (train_cli.selection_seeds)
  optimize-gains                ``1000 + i``
  evaluate, simulate, sitl      ``--seed`` (default 0) and the next ``--seeds - 1``
  sweeps                        small training seeds (0, 1, 2, ...) through the rows above
  this matrix                   ``4_000_000_000 + i``, i < 1000
  ============================  ==================================================================
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from quadgen.sim.reference.trajectory_families import REGISTRY

__all__ = ["CONDITIONS", "FULL", "MATRIX_STATIC", "MISMATCHES", "QUICK", "SEED_BASE", "TRAJECTORIES", "Matrix",
           "matrix_seeds"]

#: First seed of the matrix (see the module docstring for the seeds used elsewhere).
SEED_BASE = 4_000_000_000
#: Conditions of the full matrix (scenario names).
CONDITIONS: tuple[str, ...] = ("nominal", "drag_gyro", "wind3", "wind5", "sensor_noise", "gps_walk",
                               "motor_lag25", "motor_lag50", "outdoor")
#: Trajectories of the full matrix (named trajectories, 45 s each): the paper's task and the representative
#: of each smooth family (quadgen.sim.reference.trajectory_families.REGISTRY).
TRAJECTORIES: tuple[str, ...] = ("paper", *(family.representative for family in REGISTRY.values()))
#: Vehicle mismatch: name -> (mass factor, inertia factor) of the plant against the controller's model.
MISMATCHES: dict[str, tuple[float, float]] = {
    "none": (1.0, 1.0), "mass+20": (1.2, 1.0), "inertia+30": (1.0, 1.3), "mass_inertia-15": (0.85, 0.85),
}
#: The static gain set the matrix compares by default: ``quadgen/data/static_matrix.toml``
#: (quadgen.data.artefacts.static_set), the best single static set for the whole matrix.
MATRIX_STATIC = "matrix"
#: Seeds per cell of the full matrix.
SEEDS_PER_CELL = 8


def matrix_seeds(count: int = SEEDS_PER_CELL, first: int = SEED_BASE) -> tuple[int, ...]:
    """``count`` paired seeds from ``first`` (default: the matrix's own range)."""
    if count < 1:
        raise ValueError("a cell needs at least one seed")
    return tuple(range(first, first + count))


@dataclass(frozen=True)
class Matrix:
    """Conditions x trajectories x mismatches, each cell flown on ``seeds``."""

    conditions: tuple[str, ...] = CONDITIONS
    trajectories: tuple[str, ...] = TRAJECTORIES
    mismatches: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(MISMATCHES))
    seeds: tuple[int, ...] = field(default_factory=matrix_seeds)

    @property
    def cells(self) -> int:
        return len(self.conditions) * len(self.trajectories) * len(self.mismatches)

    def subset(self, conditions: Sequence[str] | None = None, trajectories: Sequence[str] | None = None,
               mismatches: Sequence[str] | None = None, seeds: Sequence[int] | None = None) -> Matrix:
        """A smaller matrix: the given conditions, trajectories, mismatch names, seeds (None keeps them)."""
        if mismatches is not None:
            unknown = [m for m in mismatches if m not in self.mismatches]
            if unknown:
                raise ValueError(f"unknown mismatch {unknown[0]!r}; valid: {', '.join(self.mismatches)}")
        return Matrix(conditions=tuple(conditions) if conditions is not None else self.conditions,
                      trajectories=tuple(trajectories) if trajectories is not None else self.trajectories,
                      mismatches={m: self.mismatches[m] for m in mismatches} if mismatches is not None
                      else dict(self.mismatches),
                      seeds=tuple(seeds) if seeds is not None else self.seeds)


#: The full matrix: 9 conditions x 4 trajectories x 4 mismatches, 8 seeds per cell.
FULL = Matrix()
#: A reduced matrix (``--quick``): 2 conditions x 1 trajectory x 2 mismatches, 2 seeds.
QUICK = Matrix(conditions=("nominal", "motor_lag50"), trajectories=("paper",),
               mismatches={m: MISMATCHES[m] for m in ("none", "mass+20")}, seeds=matrix_seeds(2))
