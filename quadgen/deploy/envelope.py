"""The training envelope of a deployed agent's observation, for the run-time guard (quadgen/model/guard.py).

The envelope is the box of observations S (of the agent's kind, quadgen/model/observation.py) the
agent met in the conditions it was trained in, measured by flying the agent itself there, widened by
a margin: a quarter of each element's range plus an absolute margin of its quantity (``MARGIN``),
rounded outward to 1e-3. Outside it the network extrapolates: the guard fades the agent out
(docs/guard.md).

It is stored beside the checkpoint as ``<checkpoint>.envelope.json`` (so ``make codegen`` needs no
flight) and baked into the actor's C as ``env_center`` and ``env_inv_halfwidth``.  A sealed
checkpoint also carries that record itself, under its digest (quadgen.rl.checkpoint; the shipped
agents do): :func:`stored_envelope` then refuses a different file beside it, and restores the record
where the file is missing.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.data.artefacts import ENVELOPE_SUFFIX
from quadgen.deploy.actor_export import ENVELOPE_SHAPES, NO_ENVELOPE_INV_HALFWIDTH, actor_forward_numpy
from quadgen.io.atomic import write_text
from quadgen.model import layout
from quadgen.model.params import load_params
from quadgen.rl.checkpoint import CheckpointError, load_checkpoint, observation_kind
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning import env as vec_env
from quadgen.sim.learning.env import make_flight

#: Absolute margin of each observation element by what it is: position 1 m, attitude 0.1 rad,
#: position error 0.5 m, attitude error (and its memory) 0.05 rad, velocity 0.5 m/s, body rate 0.5 rad/s.
ELEMENT_MARGIN: dict[str, float] = {
    **dict.fromkeys(("x", "y", "z"), 1.0), **dict.fromkeys(("phi", "theta", "psi"), 0.1),
    **dict.fromkeys(("e_x", "e_y", "e_z", "e_fwd", "e_right", "e_down"), 0.5),
    **dict.fromkeys(("e_phi", "e_theta", "e_psi", "m_phi", "m_theta", "m_psi"), 0.05),
    **dict.fromkeys(("v_fwd", "v_right", "v_down"), 0.5), **dict.fromkeys(("p", "q", "r"), 0.5),
}
#: Unit of each observation element.
ELEMENT_UNIT: dict[str, str] = {
    **dict.fromkeys(("x", "y", "z", "e_x", "e_y", "e_z", "e_fwd", "e_right", "e_down"), "m"),
    **dict.fromkeys(("phi", "theta", "psi", "e_phi", "e_theta", "e_psi", "m_phi", "m_theta", "m_psi"), "rad"),
    **dict.fromkeys(("v_fwd", "v_right", "v_down"), "m/s"), **dict.fromkeys(("p", "q", "r"), "rad/s"),
}
assert all(set(names) <= set(ELEMENT_MARGIN) for names in layout.OBSERVATIONS.values())


def margin(observation: str = "paper") -> tuple[float, ...]:
    """The absolute margin of each element of the ``observation`` kind."""
    return tuple(ELEMENT_MARGIN[n] for n in layout.OBSERVATIONS[observation])


#: The paper's observation's margins (the default kind).
MARGIN: tuple[float, ...] = margin("paper")
#: Share of each element's measured range added on either side.
RANGE_MARGIN = 0.25
_GRID = 1e-3


def envelope_path(checkpoint: Path) -> Path:
    """Where the envelope of ``checkpoint`` is stored."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.name + ENVELOPE_SUFFIX)


def envelope_from_observations(obs: np.ndarray, observation: str = "paper") -> dict[str, np.ndarray]:
    """Centre and half-width of the widened box around (..., 12) observations of that kind."""
    flat = np.asarray(obs, dtype=float).reshape(-1, layout.N_OBS)
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    if flat.shape[0] == 0:
        raise ValueError("no finite observations to measure an envelope from")
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    pad = RANGE_MARGIN * (hi - lo) + np.asarray(margin(observation))
    lo = np.floor((lo - pad) / _GRID) * _GRID
    hi = np.ceil((hi + pad) / _GRID) * _GRID
    return {"center": 0.5 * (lo + hi), "halfwidth": 0.5 * (hi - lo)}


def measure_envelope(arrays: Mapping[str, np.ndarray], params: Any = None, scenario: str | Any = "nominal",
                     trajectory: str | Any = "paper", seeds: Sequence[int] = (0,),
                     observation: str = "paper") -> dict[str, Any]:
    """Fly the actor (float64 reference of the deployed network) in the given conditions and return
    the envelope with the conditions it was measured in."""
    params = params if params is not None else load_params()
    flight = make_flight(params, scenario, trajectory, len(seeds), "c", observation=observation)
    observations: list[np.ndarray] = []

    def policy(obs: np.ndarray) -> np.ndarray:
        observations.append(np.array(obs, dtype=float))
        return actor_forward_numpy(arrays, obs)

    fly(flight, list(seeds), policy=policy)
    env = envelope_from_observations(np.concatenate(observations), observation)
    return {**env, "observation": observation,
            "measured_in": {"scenario": getattr(flight.scenario, "name", str(scenario)),
                                   "trajectory": str(trajectory) if isinstance(trajectory, str) else "custom",
                                   "seeds": [int(s) for s in seeds]}}


def measure_envelope_randomized(arrays: Mapping[str, np.ndarray], randomize: Mapping[str, Any],
                                observation: str, params: Any = None, episodes: int = 8, num_envs: int = 32,
                                seed: int = 20_000) -> dict[str, Any]:
    """The envelope over the training distribution of a domain-randomised agent: ``episodes`` batches of
    ``num_envs`` vehicles, each drawing its conditions and trajectory from the ``[randomize]`` table as
    in training (seeds from ``seed * 1_000_003``, disjoint from training and the matrix), flown by the
    actor (its float64 reference)."""
    params = params if params is not None else load_params()
    env = vec_env.GainTuningVecEnv(num_envs=num_envs, params=params, backend="c", seed=seed,
                                   randomize=dict(randomize), observation=observation)
    observations: list[np.ndarray] = []
    for _ in range(episodes):
        obs, _ = env.reset()
        while True:
            observations.append(np.array(obs, dtype=float))
            obs, _, terminated, truncated, _ = env.step(actor_forward_numpy(arrays, obs))
            if np.any(terminated) or np.all(truncated):
                break
    box = envelope_from_observations(np.concatenate(observations), observation)
    return {**box, "observation": observation,
            "measured_in": {"randomize": dict(randomize), "episodes": episodes, "vehicles": num_envs,
                            "seed": seed}}


def envelope_arrays(envelope: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The actor arrays ``env_center`` and ``env_inv_halfwidth`` of an envelope."""
    center = np.asarray(envelope["center"], dtype=np.float32)
    half = np.asarray(envelope["halfwidth"], dtype=float)
    if center.shape != (layout.N_OBS,) or half.shape != (layout.N_OBS,) or not np.all(half > 0):
        raise ValueError(f"an envelope has {layout.N_OBS} centres and positive half-widths")
    return {"env_center": center, "env_inv_halfwidth": (1.0 / half).astype(np.float32)}


def stored_envelope(checkpoint: Path, data: Mapping[str, Any] | None = None) -> dict[str, Any] | None:
    """The envelope record of ``checkpoint`` (as its ``.envelope.json`` holds it), or None without one.

    The file beside the checkpoint; when the checkpoint carries an envelope, the file must be that
    one, and without the file the carried one is the record.  Either way it must have been measured
    on the observation kind the actor flies on.  ``data``: the checkpoint as already read (else it is
    read here).  CheckpointError for an unreadable or mismatched envelope."""
    checkpoint = Path(checkpoint)
    data = load_checkpoint(checkpoint) if data is None else data
    carried, path = data.get("envelope"), envelope_path(checkpoint)
    if path.is_file():
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise CheckpointError(checkpoint, f"its training envelope {path.name} cannot be read: {exc}") from None
        if not isinstance(record, dict):
            raise CheckpointError(checkpoint, f"its training envelope {path.name} is not a JSON object")
        if carried is not None and record != carried:
            raise CheckpointError(checkpoint, f"its training envelope {path.name} is not the one the checkpoint "
                                              "carries (it was sealed with its envelope): put the measured one back "
                                              "or remove the file (the carried one is then used)")
    elif carried is not None:
        record = dict(carried)
    else:
        return None
    kind, flies = record.get("observation_kind", "paper"), observation_kind(data)
    if kind != flies:
        raise CheckpointError(checkpoint, f"its training envelope {path.name} was measured on the {kind!r} "
                                          f"observation, the actor flies on {flies!r}")
    return record


def load_envelope(checkpoint: Path, data: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
    """The envelope arrays of ``checkpoint`` (:func:`stored_envelope`); empty (no envelope) when there is none."""
    record = stored_envelope(checkpoint, data)
    if record is None:
        return {}
    try:
        return envelope_arrays(record)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(checkpoint, f"its training envelope {envelope_path(checkpoint).name}: {exc}") from None


def guard_arrays(checkpoint: Path) -> dict[str, np.ndarray]:
    """What the run-time guard of a deployed ``checkpoint`` reads: its envelope (:func:`load_envelope`), or
    (none stored) the unbounded one the actor's C gets, so that only the loop-health signals act."""
    stored = load_envelope(checkpoint)
    if stored:
        return stored
    return {"env_center": np.zeros(ENVELOPE_SHAPES["env_center"], dtype=np.float32),
            "env_inv_halfwidth": np.full(ENVELOPE_SHAPES["env_inv_halfwidth"], NO_ENVELOPE_INV_HALFWIDTH,
                                         dtype=np.float32)}


def envelope_json(record: Mapping[str, Any]) -> str:
    """The text of an ``.envelope.json`` holding ``record``."""
    return json.dumps(dict(record), indent=2) + "\n"


def save_envelope(checkpoint: Path, envelope: Mapping[str, Any]) -> Path:
    """Write ``envelope`` beside ``checkpoint`` (atomically)."""
    kind = str(envelope.get("observation", "paper"))
    names = layout.OBSERVATIONS[kind]
    data = {
        "center": [round(float(v), 6) for v in envelope["center"]],
        "halfwidth": [round(float(v), 6) for v in envelope["halfwidth"]],
        "observation_kind": kind,
        "observation": list(names),
        "units": {n: ELEMENT_UNIT[n] for n in names},
        "measured_in": envelope.get("measured_in", {}),
        "margin": {"absolute": list(margin(kind)), "range_share": RANGE_MARGIN},
    }
    assert all(math.isfinite(v) for v in data["center"] + data["halfwidth"])
    path = envelope_path(checkpoint)
    write_text(path, envelope_json(data))
    return path
