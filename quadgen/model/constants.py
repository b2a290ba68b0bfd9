"""Model constants as attributes, numeric or symbolic.

The symbolic model is written once against a :class:`Consts` object.  For the folded registry its
attributes are Python floats (CasADi folds them into the expression graph); for the parametric
registry, from which code is generated, they are elements of one CasADi symbol ``P`` laid out as
:data:`quadgen.model.layout.PARAMS`, so generated code takes the vehicle as data.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from quadgen.model import layout


class Consts:
    """Named access to the model constants m, l, Ixx, ..., dt (see layout.PARAMS)."""

    m: Any
    l: Any
    Ixx: Any
    Iyy: Any
    Izz: Any
    Tmax: Any
    cD_cL: Any
    b: Any
    g: Any
    N: Any
    dt: Any
    tilt_max: Any
    quadratic_pwm: Any
    vel_max_xy: Any
    vel_max_up: Any
    vel_max_down: Any
    int_max_xy: Any
    int_max_z: Any
    acc_brake_xy: Any

    def __init__(self, vector: Any) -> None:
        if isinstance(vector, np.ndarray):
            vector = [float(v) for v in vector]
        n = vector.numel() if isinstance(vector, ca.SX) else len(vector)
        if n != layout.N_PARAMS:
            raise ValueError(f"model constants need {layout.N_PARAMS} values in the order {layout.PARAMS}")
        for i, name in enumerate(layout.PARAMS):
            setattr(self, name, vector[i])

    def inertia(self) -> ca.SX:
        """Diagonal inertia matrix I."""
        return ca.diag(ca.vertcat(self.Ixx, self.Iyy, self.Izz))
