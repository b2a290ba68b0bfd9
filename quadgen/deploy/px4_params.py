"""The PX4 parameters of the quadgen_rl module (px4_app/.../module.yaml) that carry quadgen's model.

One home for the names: every gain of :data:`quadgen.model.layout.GAINS` is ``QG_<NAME>``; the
controller constants of :data:`CONTROLLER_PARAMS` (model constants P, layout.PARAMS, that a user
tunes per vehicle) have the PX4 names below.  ``px4_values(params)`` is what a run (or a user's
``.params`` file) sets for a parameter set, e.g. the deployable controller's
(quadgen/data/controllers/cascade.toml).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Final

from quadgen.model import layout
from quadgen.model.params import Params

#: Model constants (layout.PARAMS) the module exposes as PX4 parameters, by PX4 name: the
#: controller constants a user tunes per vehicle, and the vehicle the controller is told (eqs 1-5:
#: mass, arm, inertia, motor thrust, yaw torque ratio), so that another vehicle flies without new
#: firmware (``quadgen px4 --write-params`` or the identified vehicle's .params file).
CONTROLLER_PARAMS: Final[dict[str, str]] = {
    "QG_BRAKE_ACC": "acc_brake_xy",
    "QG_IMAX_XY": "int_max_xy",
    "QG_IMAX_Z": "int_max_z",
    "QG_MASS": "m",
    "QG_ARM": "l",
    "QG_IXX": "Ixx",
    "QG_IYY": "Iyy",
    "QG_IZZ": "Izz",
    "QG_TMAX": "Tmax",
    "QG_CD_CL": "cD_cL",
}


def gain_param(gain: str) -> str:
    """PX4 name of a gain of layout.GAINS (``kP1_att`` -> ``QG_KP1_ATT``)."""
    if gain not in layout.GAINS:
        raise KeyError(f"{gain!r} is not one of {', '.join(layout.GAINS)}")
    return f"QG_{gain.upper()}"


def px4_values(params: Params) -> dict[str, float]:
    """The module's gain and controller parameters for ``params`` (PX4 name -> value)."""
    out = {gain_param(g): float(v) for g, v in zip(layout.GAINS, params.gains.to_vector(), strict=True)}
    p = params.to_vector()
    out.update({name: float(p[layout.PARAMS.index(field)]) for name, field in CONTROLLER_PARAMS.items()})
    return out


#: MAV_PARAM_TYPE of a QGroundControl parameter file line: REAL32 (every QG_* value), INT32.
_REAL32, _INT32 = 9, 6


def qgc_text(values: Mapping[str, float], title: str, int_names: Collection[str] = ()) -> str:
    """``values`` as a QGroundControl parameter file (Parameters -> Tools -> Load from file):
    ``vehicle-id component-id NAME VALUE TYPE`` lines, tab separated, after a ``# title`` line; the
    names of ``int_names`` INT32, the others REAL32."""
    lines = [f"# {title} (QGroundControl: Parameters, Tools, Load from file)",
             "# Vehicle-Id\tComponent-Id\tName\tValue\tType"]
    lines += [f"1\t1\t{k}\t{v:.9g}\t{_INT32 if k in int_names else _REAL32}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def qgc_params_text(params: Params, name: str) -> str:
    """The module's parameters for ``params`` as a QGroundControl parameter file (:func:`qgc_text`)."""
    return qgc_text(px4_values(params), f"quadgen_rl parameters of the {name} controller")
