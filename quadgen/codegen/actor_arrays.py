"""The deployed actor as arrays: names and shapes, validation, and the float64 reference forward pass.

The actor is the 12-128-128-5 network of the paper's DDPG agent (eqs 24-25 of the paper: normalised
observation, two tanh hidden layers, a tanh output clipped to [-1, 1]).  ``Actor.export_arrays()``
(quadgen.rl) gives these arrays from a checkpoint; the weights data file
(:mod:`quadgen.codegen.actor_weights`) stores them; the actor backend
(:mod:`quadgen.codegen.actor_c`) prints them, compressed (:mod:`quadgen.codegen.actor_quant`), as C.
Only numpy here: code generation needs no torch.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

#: Array names and shapes (n_obs, n_h1, n_h2, n_act = 12, 128, 128, 5), docs/CONTRACTS.md "Actor".
N_OBS, N_H1, N_H2, N_ACT = 12, 128, 128, 5
ARRAY_SHAPES: dict[str, tuple[int, ...]] = {
    "obs_mean": (N_OBS,),
    "obs_scale": (N_OBS,),
    "W1": (N_H1, N_OBS),
    "b1": (N_H1,),
    "W2": (N_H2, N_H1),
    "b2": (N_H2,),
    "W3": (N_ACT, N_H2),
    "b3": (N_ACT,),
}
#: The training envelope of the observation (quadgen/deploy/envelope.py), optional: centre and inverse
#: half-width of each element (u = (S - c) / h; the run-time guard of quadgen/model/guard.py trips at
#: |u| > 1).  Without it the envelope is unbounded for the guard (half-width 1e6).
ENVELOPE_SHAPES: dict[str, tuple[int, ...]] = {"env_center": (N_OBS,), "env_inv_halfwidth": (N_OBS,)}
NO_ENVELOPE_INV_HALFWIDTH = 1e-6
#: Every array the actor's C is rendered from, in the order the weights file lists them.
ALL_SHAPES: dict[str, tuple[int, ...]] = {**ARRAY_SHAPES, **ENVELOPE_SHAPES}
#: Plausibility bound of every parameter of a deployed actor (weights, biases, normalisation,
#: envelope): |x| <= 1e4, the one bound of the checkpoint check (quadgen.rl.checkpoint.check_plausible)
#: and of the actor's C.  Trained weights are O(1) (the shipped agent's largest is 2.72, an output
#: bias; Adam moves a weight by about the learning rate per update, 1e-4 x 1e6 updates = 100 at most)
#: and tanh saturates past 10; the normalisation and envelope constants are means and inverse spreads
#: of observations in SI units.  A larger value is corruption (a flipped exponent bit gives 1e24), never
#: training, and an int8 row scaled to it would lose every other weight of its row: a checkpoint holding
#: one is refused, and the actor's C refuses it (quadgen.codegen.actor_quant).
PLAUSIBLE_ABS = 1e4


class ActorArraysError(ValueError):
    """Actor arrays that do not fit the deployed network (names, shapes, non-finite values)."""


def check_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Validate names and shapes (docs/CONTRACTS.md) and return every array of :data:`ALL_SHAPES` as
    float32; a missing envelope becomes the unbounded one."""
    missing = set(ARRAY_SHAPES) - set(arrays)
    if missing:
        raise ActorArraysError(f"actor arrays missing: {sorted(missing)}")
    out: dict[str, np.ndarray] = {}
    for name, shape in ARRAY_SHAPES.items():
        a = np.asarray(arrays[name], dtype=np.float32)
        if a.shape != shape:
            raise ActorArraysError(f"actor array {name} has shape {a.shape}, expected {shape}")
        if not np.all(np.isfinite(a)):
            raise ActorArraysError(f"actor array {name} contains NaN or Inf")
        out[name] = a
    for name, shape in ENVELOPE_SHAPES.items():
        if name not in arrays:
            fill = 0.0 if name == "env_center" else NO_ENVELOPE_INV_HALFWIDTH
            out[name] = np.full(shape, fill, dtype=np.float32)
            continue
        a = np.asarray(arrays[name], dtype=np.float32)
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise ActorArraysError(f"actor array {name} must be {shape[0]} finite values, got shape {a.shape}")
        if name == "env_inv_halfwidth" and not np.all(a > 0):
            raise ActorArraysError("actor array env_inv_halfwidth must be positive")
        out[name] = a
    return out


def num_params(arrays: Mapping[str, np.ndarray]) -> int:
    """Weights and biases of the three layers (18,821 for 12-128-128-5)."""
    return int(sum(np.asarray(arrays[k]).size for k in ("W1", "b1", "W2", "b2", "W3", "b3")))


def random_actor_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    """Fixed-seed actor arrays with the contract's shapes and a realistic scale (~1/sqrt(fan_in))."""
    rng = np.random.default_rng(seed)

    def layer(n_out: int, n_in: int) -> tuple[np.ndarray, np.ndarray]:
        bound = 1.0 / np.sqrt(n_in)
        w = rng.uniform(-bound, bound, size=(n_out, n_in))
        b = rng.uniform(-bound, bound, size=n_out)
        return w.astype(np.float32), b.astype(np.float32)

    w1, b1 = layer(N_H1, N_OBS)
    w2, b2 = layer(N_H2, N_H1)
    w3, b3 = layer(N_ACT, N_H2)
    return {
        "obs_mean": rng.normal(0.0, 0.5, N_OBS).astype(np.float32),
        "obs_scale": rng.uniform(0.5, 2.0, N_OBS).astype(np.float32),
        "W1": w1, "b1": b1, "W2": w2, "b2": b2, "W3": w3, "b3": b3,
    }


def random_observations(n: int, seed: int = 1, spread: float = 2.0) -> np.ndarray:
    """``n`` float32 observation vectors, normal around 0 with standard deviation ``spread``."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n, N_OBS)) * spread).astype(np.float32)


def actor_forward_numpy(arrays: Mapping[str, np.ndarray], obs: np.ndarray,
                        dtype: type[np.floating] = np.float64) -> np.ndarray:
    """Reference forward pass of the actor (eqs 24-25): ``(obs_dim,)`` or ``(B, obs_dim)`` observations
    to actions in [-1, 1], from the arrays of ``Actor.export_arrays()``.

    By default the float32 parameters and observations are widened exactly to float64 and all
    arithmetic is double, so this is the exact value the float32 network approximates (any network
    width; the shapes are not checked here); the deployed C computes the compressed network of
    :func:`quadgen.codegen.actor_quant.compressed_forward_numpy`, within the bound of
    :mod:`quadgen.codegen.actor_bound` of this one.  ``dtype=np.float32`` computes
    in single precision, as the torch network does (about twice as fast, for the training loop's
    action selection; within about 1e-7 of the double result).
    """
    a = {k: np.asarray(arrays[k], dtype=dtype) for k in ARRAY_SHAPES}
    z = (np.asarray(obs, dtype=dtype) - a["obs_mean"]) * a["obs_scale"]
    h1 = np.tanh(z @ a["W1"].T + a["b1"])
    h2 = np.tanh(h1 @ a["W2"].T + a["b2"])
    return np.clip(np.tanh(h2 @ a["W3"].T + a["b3"]), -1.0, 1.0)
