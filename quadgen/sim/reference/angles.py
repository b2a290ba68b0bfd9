"""The one angle wrap for arrays outside the flight loop: the registry's ``wrap_angle``
(quadgen/model/kinematics.py, generated into generated/python/quadgen_sim.py), on any shape.

Everything that wraps an angle (the simulator's true attitude error, the SITL loop, trajectory yaw
continuity, controller logs) calls this or the backend's ``wrap_angle``; nothing writes its own.
"""

from __future__ import annotations

from functools import cache
from types import ModuleType
from typing import Any

import numpy as np

from quadgen.codegen.pyload import generated_file, load_python

__all__ = ["wrap"]


def wrap(a: Any) -> np.ndarray:
    """``a`` (any shape) wrapped to (-pi, pi], as the controller wraps the yaw error."""
    arr = np.asarray(a, dtype=float)
    flat = np.ascontiguousarray(arr.reshape(-1, 1))
    if flat.shape[0] == 0:
        return arr.copy()
    module = _generated_sim()
    return np.asarray(module.wrap_angle(flat), dtype=float).reshape(arr.shape)


@cache
def _generated_sim() -> ModuleType:
    return load_python(generated_file("python/quadgen_sim.py"))
