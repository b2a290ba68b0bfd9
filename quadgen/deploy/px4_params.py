"""The PX4 parameters of the quadgen_rl module as a run or a user sets them: a QGroundControl parameter file.

The parameters themselves (names, types, defaults, ranges, the C field each fills) are described once in
:mod:`quadgen.codegen.px4_module_params`, which generated/px4/module.yaml and
generated/c/quadgen_px4_params.h are rendered from: every gain of :data:`quadgen.model.layout.GAINS` is
``QG_<NAME>`` (:func:`gain_param`), the controller constants have the PX4 names of
:data:`CONTROLLER_PARAMS`.  ``px4_values(params)`` is what a run (or a user's ``.params`` file) sets for
a parameter set, e.g. the deployable controller's (quadgen/data/controllers/cascade.toml).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping

from quadgen.codegen.px4_module_params import CONTROLLER_PARAMS, gain_param, px4_values
from quadgen.model.params import Params

__all__ = ["CONTROLLER_PARAMS", "gain_param", "px4_values", "qgc_params_text", "qgc_text"]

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
