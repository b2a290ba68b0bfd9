"""The reward kinds of the gain-tuning environment: the one registry of them (docs/architecture.md).

Each vehicle's reward per agent step is one of:

- ``eq26`` (the default): the paper's binned reward of ||e_eta||, eq (26), computed by the generated code
  (quadgen/model/reward.py) together with the observation;
- ``squared_error``: minus the squared error norm, scaled (``-100 ||e_eta||^2``), whose episode sum is what
  the RMSE measures.  Eq (26) saturates when most steps exceed 0.04 rad (outdoors: about 600 of 900
  steps), leaving the agent little signal;
- ``paired_squared_error``: the squared-error reward minus that of a *reference vehicle*, a shadow copy of
  each vehicle that flies fixed reference gains through the same disturbance realisation (same seed: same
  wind, gusts, sensor noise and GPS error).  The shadow's error does not depend on the agent's actions, so
  the optimal policy is unchanged, but the common part of the two errors (outdoors, in a one-off
  measurement: a per-step correlation of 0.97) drops out of the critic's targets: common random numbers,
  a simulation-only variance reduction;
- ``paired_position_squared_error``: the same, of the position error ||r_p - p|| of the true position
  (m) instead of ||e_eta||: an agent of the deployed controller, which is judged on position
  (docs/px4_sih.md), trained on what it is judged on.  Its ``best.pt`` is chosen on the position RMSE.

The environment (quadgen/sim/learning/env.py), ``quadgen train --reward`` (its choices and help), the manual-gain
baseline (quadgen/rl/training_task.py) and a sweep's ``[train].reward`` take the names, the default and
the per-step rewards from :data:`REWARD_KINDS`; a new kind is one entry here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["DEFAULT_REWARD", "ERROR_UNITS", "PAIRED_POSITION_REWARD", "REWARD_HELP", "REWARD_KINDS",
           "SQUARED_ERROR_SCALE", "RewardKind", "check_reward", "position_error_norm", "step_error", "step_reward"]

SQUARED_ERROR_SCALE = 100.0


def position_error_norm(x: Any, ref: Any) -> np.ndarray:
    """||r_p - p|| of the true position (x: (..., 12) state, ref: (..., layout.N_REF) reference; m); an axis
    whose reference is NaN ("not controlled") counts 0."""
    d = np.asarray(ref, dtype=float)[..., :3] - np.asarray(x, dtype=float)[..., :3]
    d = np.where(np.isnan(np.asarray(ref, dtype=float)[..., :3]), 0.0, d)
    return np.sqrt(np.sum(d * d, axis=-1))


def _squared(err_norm: np.ndarray) -> np.ndarray:
    """err_norm squared, a non-finite error counted as 10 rad (an error norm is never negative)."""
    e = np.asarray(err_norm, dtype=float)
    return np.where(e < np.inf, e, 10.0) ** 2  # NaN and +inf fail the test; -inf squares to +inf either way


def _eq26(err_norm: np.ndarray, backend: Any, reference_err: np.ndarray | None) -> np.ndarray:
    return backend.reward(np.asarray(err_norm, dtype=float)[:, None]).ravel()  # eq (26), generated


def _squared_error(err_norm: np.ndarray, backend: Any, reference_err: np.ndarray | None) -> np.ndarray:
    return -SQUARED_ERROR_SCALE * _squared(err_norm)


def _paired_squared_error(err_norm: np.ndarray, backend: Any, reference_err: np.ndarray | None) -> np.ndarray:
    if reference_err is None:
        raise ValueError("the paired reward needs the reference vehicles' error")
    return -SQUARED_ERROR_SCALE * (_squared(err_norm) - _squared(reference_err))


@dataclass(frozen=True)
class RewardKind:
    """One reward kind: its line of ``quadgen train --reward``'s help, its per-step reward
    ``step(err_norm, backend, reference_err)``, whether the flight's step already computes it
    (``generated``: eq 26 with the observation) and whether it needs the reference vehicles (``paired``)."""

    help: str
    step: Callable[[np.ndarray, Any, np.ndarray | None], np.ndarray]
    generated: bool = False
    paired: bool = False
    #: The error the reward is of: ``attitude`` (||e_eta||, rad) or ``position`` (||r_p - p||, m).
    error: str = "attitude"


#: The paired reward, the robust recipe's (configs/robust.toml).
PAIRED_REWARD = "paired_squared_error"
#: The reward kinds by name (see the module docstring).
REWARD_KINDS: dict[str, RewardKind] = {
    "eq26": RewardKind("the paper's binned reward", _eq26, generated=True),
    "squared_error": RewardKind("-100 ||e_eta||^2 per step", _squared_error),
    PAIRED_REWARD: RewardKind("that minus the same of a reference vehicle flying the --init-gains (else "
                              "manual) gains through the same disturbances", _paired_squared_error, paired=True),
}
#: The unit of each kind of error (RewardKind.error).
ERROR_UNITS: dict[str, str] = {"attitude": "rad", "position": "m"}
#: The paired reward of the position error (an agent of the deployed controller).
PAIRED_POSITION_REWARD = "paired_position_squared_error"
REWARD_KINDS[PAIRED_POSITION_REWARD] = RewardKind(
    "the paired reward of the position error ||r_p - p|| (m) instead of ||e_eta||; best.pt chosen on position",
    _paired_squared_error, paired=True, error="position")
#: The reward a training flies unless told otherwise: the paper's.
DEFAULT_REWARD = "eq26"
#: ``quadgen train --reward``'s help: each kind and what it is, the default marked.
REWARD_HELP = "; ".join(f"{name}: {kind.help}{' (default)' if name == DEFAULT_REWARD else ''}"
                        for name, kind in REWARD_KINDS.items())


def check_reward(kind: str) -> RewardKind:
    """The registered kind ``kind``; ValueError naming the valid ones otherwise."""
    if kind not in REWARD_KINDS:
        raise ValueError(f"unknown reward {kind!r}; valid: {', '.join(REWARD_KINDS)}")
    return REWARD_KINDS[kind]


def step_error(kind: str, err_norm: np.ndarray, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The error of each vehicle that ``kind`` rewards: ``err_norm`` (||e_eta||) or the position error of the
    true state ``x`` against the reference ``ref`` (:func:`position_error_norm`)."""
    if check_reward(kind).error == "position":
        return position_error_norm(x, ref)
    return err_norm


def step_reward(kind: str, err_norm: np.ndarray, backend: Any,
                reference_err: np.ndarray | None = None) -> np.ndarray:
    """Per-step reward of each vehicle for ``kind`` (``reference_err``: the shadow's, paired only)."""
    return check_reward(kind).step(err_norm, backend, reference_err)
