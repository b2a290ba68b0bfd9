"""The training envelope of a deployed agent's observation, for the run-time guard (quadgen/model/guard.py).

The envelope is the box of observations S = [p, eta, e_p, e_eta] the agent met in the conditions it
was trained in, measured by flying the agent itself there, widened by a margin: a quarter of each
element's range plus an absolute margin of its quantity (``MARGIN``), rounded outward to 1e-3.
Outside it the network extrapolates: the guard fades the agent out (docs/guard.md).

It is stored beside the checkpoint as ``<checkpoint>.envelope.json`` (so ``make codegen`` needs no
flight) and baked into the actor's C as ``env_center`` and ``env_inv_halfwidth``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.model import layout

#: Absolute margin of each observation element: position 1 m, attitude 0.1 rad, position error
#: 0.5 m, attitude error 0.05 rad.
MARGIN: tuple[float, ...] = (1.0,) * 3 + (0.1,) * 3 + (0.5,) * 3 + (0.05,) * 3
#: Share of each element's measured range added on either side.
RANGE_MARGIN = 0.25
_GRID = 1e-3


def envelope_path(checkpoint: Path) -> Path:
    """Where the envelope of ``checkpoint`` is stored."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.name + ".envelope.json")


def envelope_from_observations(obs: np.ndarray) -> dict[str, np.ndarray]:
    """Centre and half-width of the widened box around (..., 12) observations."""
    flat = np.asarray(obs, dtype=float).reshape(-1, layout.N_OBS)
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    if flat.shape[0] == 0:
        raise ValueError("no finite observations to measure an envelope from")
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    pad = RANGE_MARGIN * (hi - lo) + np.asarray(MARGIN)
    lo = np.floor((lo - pad) / _GRID) * _GRID
    hi = np.ceil((hi + pad) / _GRID) * _GRID
    return {"center": 0.5 * (lo + hi), "halfwidth": 0.5 * (hi - lo)}


def measure_envelope(arrays: Mapping[str, np.ndarray], params: Any = None, scenario: str | Any = "nominal",
                     trajectory: str | Any = "paper", seeds: Sequence[int] = (0,)) -> dict[str, Any]:
    """Fly the actor (float64 reference of the deployed network) in the given conditions and return
    the envelope with the conditions it was measured in."""
    from quadgen.deploy.actor_export import actor_forward_numpy
    from quadgen.model.params import load_params
    from quadgen.sim.env import make_flight
    from quadgen.sim.runner import fly

    params = params if params is not None else load_params()
    flight = make_flight(params, scenario, trajectory, len(seeds), "c")
    observations: list[np.ndarray] = []

    def policy(obs: np.ndarray) -> np.ndarray:
        observations.append(np.array(obs, dtype=float))
        return actor_forward_numpy(arrays, obs)

    fly(flight, list(seeds), policy=policy)
    env = envelope_from_observations(np.concatenate(observations))
    return {**env, "measured_in": {"scenario": getattr(flight.scenario, "name", str(scenario)),
                                   "trajectory": str(trajectory) if isinstance(trajectory, str) else "custom",
                                   "seeds": [int(s) for s in seeds]}}


def envelope_arrays(envelope: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The actor arrays ``env_center`` and ``env_inv_halfwidth`` of an envelope."""
    center = np.asarray(envelope["center"], dtype=np.float32)
    half = np.asarray(envelope["halfwidth"], dtype=float)
    if center.shape != (layout.N_OBS,) or half.shape != (layout.N_OBS,) or not np.all(half > 0):
        raise ValueError(f"an envelope has {layout.N_OBS} centres and positive half-widths")
    return {"env_center": center, "env_inv_halfwidth": (1.0 / half).astype(np.float32)}


def load_envelope(checkpoint: Path) -> dict[str, np.ndarray]:
    """The envelope arrays stored beside ``checkpoint``; empty (no envelope) when there is none."""
    path = envelope_path(checkpoint)
    if not path.is_file():
        return {}
    data = json.loads(path.read_text())
    return envelope_arrays(data)


def guard_arrays(checkpoint: Path) -> dict[str, np.ndarray]:
    """What the run-time guard of a deployed ``checkpoint`` reads: its stored envelope, or (none
    stored) the unbounded one the actor's C gets, so that only the loop-health signals act."""
    from quadgen.deploy.actor_export import ENVELOPE_SHAPES, NO_ENVELOPE_INV_HALFWIDTH

    stored = load_envelope(checkpoint)
    if stored:
        return stored
    return {"env_center": np.zeros(ENVELOPE_SHAPES["env_center"], dtype=np.float32),
            "env_inv_halfwidth": np.full(ENVELOPE_SHAPES["env_inv_halfwidth"], NO_ENVELOPE_INV_HALFWIDTH,
                                         dtype=np.float32)}


def save_envelope(checkpoint: Path, envelope: Mapping[str, Any]) -> Path:
    """Write ``envelope`` beside ``checkpoint`` (atomically)."""
    from quadgen.io.atomic import write_text

    data = {
        "center": [round(float(v), 6) for v in envelope["center"]],
        "halfwidth": [round(float(v), 6) for v in envelope["halfwidth"]],
        "observation": ["x", "y", "z", "phi", "theta", "psi", "e_x", "e_y", "e_z", "e_phi", "e_theta", "e_psi"],
        "units": {"x y z e_x e_y e_z": "m", "phi theta psi e_phi e_theta e_psi": "rad"},
        "measured_in": envelope.get("measured_in", {}),
        "margin": {"absolute": list(MARGIN), "range_share": RANGE_MARGIN},
    }
    assert all(math.isfinite(v) for v in data["center"] + data["halfwidth"])
    path = envelope_path(checkpoint)
    write_text(path, json.dumps(data, indent=2) + "\n")
    return path
