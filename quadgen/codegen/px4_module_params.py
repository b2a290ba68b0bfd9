"""The PX4 parameters of the quadgen_rl module, described once: what ``generated/px4/module.yaml`` (PX4's
parameter definitions) and ``generated/c/quadgen_px4_params.h`` (which field of the generated C each one
fills) are rendered from (:mod:`quadgen.codegen.px4_module`).

Derived, not copied:

- the names: every gain of :data:`quadgen.model.layout.GAINS` is ``QG_<NAME>`` (:func:`gain_param`);
  the model constants (layout.PARAMS) a user tunes per vehicle have the PX4 names of
  :data:`CONTROLLER_PARAMS`;
- the defaults: the deployable controller's (:data:`quadgen.model.params.DEPLOYED`, its gains, its
  constants and its gain-law range a of eq 22; :func:`px4_values`);
- the gains' ranges: the box the generated ``quadgen_autopilot_config_check`` holds the manual gains to
  (:func:`quadgen.codegen.autopilot_c.gain_box`, from the plausibility envelope
  quadgen/model/plausibility.py), so that no value QGroundControl lets a user set is refused by the module.

Written here once (they have no other home): the texts, the display hints (decimal places, increment),
the ranges of the constants, and the parameters that are not the model's (``QG_GAIN_A``, ``QG_ACTOR_EN``,
``QG_GUARD_EN``, ``QG_SP_TIMEOUT``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Final

from quadgen.codegen.autopilot_c import gain_box
from quadgen.model import layout
from quadgen.model.params import DEPLOYED, Params, load_controller

__all__ = ["CONTROLLER_PARAMS", "GROUP", "KINDS", "MAX_NAME", "MODULE_NAME", "TARGETS", "TYPES", "ModuleParam",
           "gain_param", "module_params", "param_for", "param_names", "px4_values"]

#: The PX4 module (module.yaml's module_name) and the parameter group QGroundControl lists them in.
MODULE_NAME: Final[str] = "quadgen_rl"
GROUP: Final[str] = "quadgen RL gain tuning"
#: PX4's parameter name limit (param_find and the parameter tables hold 16 characters).
MAX_NAME: Final[int] = 16
#: Parameter types of module.yaml (PX4 stores a boolean as an int32 of 0 or 1) and the C type of the
#: field each fills (a boolean: a uint32_t of 0 or 1, as quadgen_autopilot_config_t's flags).
TYPES: Final[dict[str, str]] = {"float": "float", "int32": "int32_t", "boolean": "uint32_t"}
#: What a parameter is, and the struct its field lies in: the generated autopilot's configuration
#: (``quadgen_autopilot_config_t``), or the module's own parameters (``quadgen_px4_module_params_t``
#: of the generated header: what the PX4 glue reads itself, not the generated C).
KINDS: Final[dict[str, str]] = {
    "gain": "a manual gain (table 4, eqs 9-13): manual.<gain>",
    "constant": "a vehicle constant (eqs 1-5) or a loop limit: params.<name>",
    "gain_law": "the range a of the gain law (eq 22)",
    "flag": "a switch of the autopilot (0 or 1)",
    "module": "a parameter of the PX4 glue itself",
}
#: The struct a parameter of each kind fills.
TARGETS: Final[dict[str, str]] = {"gain": "config", "constant": "config", "gain_law": "config", "flag": "config",
                                  "module": "module"}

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


@dataclass(frozen=True)
class ModuleParam:
    """One PX4 parameter of the module: its module.yaml entry (``type`` one of :data:`TYPES`; ``minimum``,
    ``maximum``, ``decimal``, ``increment`` and ``unit`` where it has them) and the C field it fills
    (``field``, a member path of the struct of its ``kind``'s :data:`TARGETS`)."""

    name: str
    type: str
    default: float
    short: str
    long: str
    kind: str
    field: str
    minimum: float | None = None
    maximum: float | None = None
    decimal: int | None = None
    increment: float | None = None
    unit: str = ""

    @property
    def target(self) -> str:
        """``config`` (quadgen_autopilot_config_t) or ``module`` (quadgen_px4_module_params_t)."""
        return TARGETS[self.kind]

    @property
    def c_type(self) -> str:
        """The C type of the field it fills."""
        return TYPES[self.type]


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


_TUNED_LONG = "Manual value; the actor rescales it online by (1 + a n) (eq 22)."
_INTEGRAL_LONG = ("Integral action of the velocity loop (1/s), with anti-windup; 0 turns it off (the paper's "
                  "controller).")
_Z_LONG = "Manual gain of the altitude law (eq 9), table 4 of the paper."
_XY_LONG = "Manual gain of the horizontal position law (eq 11), x and y alike."

#: Per gain of layout.GAINS: the short text, the long one (None: the tuned or the integral gains' own),
#: decimal places and increment in QGroundControl.
_GAIN_TEXT: Final[dict[str, tuple[str, str | None, int, float]]] = {
    "kP1_z": ("Altitude position gain k_P1,z", _Z_LONG, 3, 0.1),
    "kP2_z": ("Altitude velocity gain k_P2,z", _Z_LONG, 3, 0.1),
    "kP1_xy": ("Horizontal position gain k_P1,xy", _XY_LONG, 3, 0.01),
    "kP2_xy": ("Horizontal velocity gain k_P2,xy", _XY_LONG, 3, 0.01),
    "kD_xy": ("Horizontal derivative gain k_D,xy", "Gain of the filtered derivative of the horizontal law (eq 11).",
              4, 0.01),
    "kP1_att": ("Roll/pitch angle gain k_P1,phi-theta", None, 3, 0.01),
    "kP1_psi": ("Yaw angle gain k_P1,psi", None, 3, 0.01),
    "kP2_att": ("Roll/pitch rate gain k_P2,phi-theta", None, 3, 0.01),
    "kP2_psi": ("Yaw rate gain k_P2,psi", None, 4, 0.01),
    "kD_att": ("Roll/pitch derivative gain k_D,phi-theta", None, 5, 0.001),
    "kI_z": ("Vertical velocity integral gain k_I,z", None, 3, 0.01),
    "kI_xy": ("Horizontal velocity integral gain k_I,xy", None, 3, 0.01),
}

#: Per constant of CONTROLLER_PARAMS: short text, long text, minimum, maximum, decimal places, increment.
_CONSTANT_TEXT: Final[dict[str, tuple[str, str, float, float, int, float]]] = {
    "QG_BRAKE_ACC": ("Braking deceleration of a position step",
                     "The horizontal position term is limited to sqrt(2 a |e|) so that a long step arrives without "
                     "overshoot (m/s^2).", 0.5, 1000.0, 2, 0.1),
    "QG_IMAX_XY": ("Anti-windup bound of the horizontal velocity integrators",
                   "The integrators' acceleration stays within this (m/s^2).", 0.01, 10.0, 2, 0.1),
    "QG_IMAX_Z": ("Anti-windup bound of the vertical velocity integrator",
                  "The integrator's acceleration stays within this (m/s^2); about g times the hover-thrust error "
                  "it may absorb.", 0.01, 10.0, 2, 0.1),
    "QG_MASS": ("Vehicle mass told to the controller",
                "Total mass (kg) of eqs (1)-(2), for the hover thrust m g and the position loops' feed-forward.",
                0.05, 50.0, 3, 0.01),
    "QG_ARM": ("Arm length told to the controller", "Centre to rotor (m) of the X frame's torque map, eq (5).",
               0.02, 2.0, 3, 0.005),
    "QG_IXX": ("Roll inertia told to the controller", "Ixx (kg m^2) of the feedback linearisation, eq (13).",
               1e-05, 5.0, 5, 0.0001),
    "QG_IYY": ("Pitch inertia told to the controller", "Iyy (kg m^2) of the feedback linearisation, eq (13).",
               1e-05, 5.0, 5, 0.0001),
    "QG_IZZ": ("Yaw inertia told to the controller", "Izz (kg m^2) of the feedback linearisation, eq (13).",
               1e-05, 10.0, 5, 0.0001),
    "QG_TMAX": ("Maximum thrust of one motor told to the controller",
                "Thrust (N) at full command, the motor command being T / QG_TMAX (linear map).", 0.1, 500.0, 2, 0.01),
    "QG_CD_CL": ("Yaw torque per newton of thrust told to the controller",
                 "cD/cL (m) of eq (5), the yaw torque per unit thrust difference.", 0.0001, 0.5, 4, 0.0001),
}


def _gains(deployed: Params) -> list[ModuleParam]:
    box = {name: (float(lo.removesuffix("f")), float(hi.removesuffix("f"))) for name, lo, hi in gain_box()}
    values = px4_values(deployed)
    out = []
    for gain in layout.GAINS:
        short, long, decimal, increment = _GAIN_TEXT[gain]
        if long is None:
            long = _INTEGRAL_LONG if gain in layout.INTEGRAL_GAINS else _TUNED_LONG
        name = gain_param(gain)
        out.append(ModuleParam(name, "float", values[name], short, long, "gain", f"manual.{gain}", *box[gain],
                               decimal, increment))
    return out


def _constants(deployed: Params) -> list[ModuleParam]:
    values = px4_values(deployed)
    return [ModuleParam(name, "float", values[name], short, long, "constant", f"params.{field}", lo, hi, decimal,
                        increment)
            for (name, field), (short, long, lo, hi, decimal, increment)
            in zip(CONTROLLER_PARAMS.items(), (_CONSTANT_TEXT[n] for n in CONTROLLER_PARAMS), strict=True)]


def _others(deployed: Params) -> list[ModuleParam]:
    return [
        ModuleParam("QG_GAIN_A", "float", float(deployed.agent.gain_law_a), "Gain-law range a",
                    "The tuned gains are k = k0 (1 + a n) with the actor's action n in [-1, 1] (eq 22). Values "
                    "outside [0, 1) make the generated code fall back to the manual gains.", "gain_law", "a",
                    0.0, 0.99, 2, 0.05),
        ModuleParam("QG_ACTOR_EN", "boolean", 0, "Online gain tuning by the actor",
                    "If disabled, the five tuned gains stay at their manual values (n = 0) and the status reports "
                    "it. Off by default, since the shipped agent was trained around the paper's gains, not the "
                    "deployable controller's (the QG_* defaults).", "flag", "actor_enabled"),
        ModuleParam("QG_GUARD_EN", "boolean", 1, "Run-time guard of the agent",
                    "If enabled, the agent's action fades to the manual gains while the observation is outside the "
                    "agent's training envelope or the attitude loop is failing (mean attitude error above 20 "
                    "degrees RMS, or the motors desaturating half of the time), and fades back in after "
                    "(docs/guard.md).", "flag", "guard_enabled"),
        ModuleParam("QG_SP_TIMEOUT", "float", 1.0, "Setpoint timeout",
                    "In a mode with position control, a trajectory_setpoint older than this is not flown; quadgen "
                    "holds the position and heading where the timeout began and reports it (a backstop behind the "
                    "commander's own failsafes, e.g. COM_OF_LOSS_T for Offboard).", "module", "sp_timeout",
                    0.1, 10.0, 1, 0.1, unit="s"),
    ]


def _check(params: tuple[ModuleParam, ...]) -> None:
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise ValueError(f"module parameters named twice: {sorted(n for n in names if names.count(n) > 1)}")
    for p in params:
        if len(p.name) > MAX_NAME or not p.name.isupper() or not p.name.replace("_", "").isalnum():
            raise ValueError(f"{p.name!r} is not a PX4 parameter name (A-Z, 0-9, _, at most {MAX_NAME} characters)")
        if p.type not in TYPES or p.kind not in KINDS:
            raise ValueError(f"{p.name}: type {p.type!r} or kind {p.kind!r} unknown")
        if p.minimum is not None and p.maximum is not None and not p.minimum <= p.default <= p.maximum:
            raise ValueError(f"{p.name}: default {p.default} outside [{p.minimum}, {p.maximum}]")
        for text in (p.short, p.long):
            # module.yaml writes them as plain scalars: nothing YAML would read otherwise
            if ": " in text or " #" in text or text[:1] in "!&*[]{}|>'\"%@`#,?:-" or "\n" in text:
                raise ValueError(f"{p.name}: text {text!r} is not a plain YAML scalar")
    fields = [(p.target, p.field) for p in params]
    if len(set(fields)) != len(fields):
        raise ValueError("two module parameters fill the same C field")


@lru_cache(maxsize=1)
def module_params() -> tuple[ModuleParam, ...]:
    """Every PX4 parameter of the module, in module.yaml's order: the gains (layout.GAINS), the constants
    (:data:`CONTROLLER_PARAMS`), the gain-law range, the switches and the module's own."""
    deployed = load_controller(DEPLOYED)
    out = (*_gains(deployed), *_constants(deployed), *_others(deployed))
    _check(out)
    return out


def param_for(field: str) -> ModuleParam:
    """The parameter that fills C field ``field`` (``"actor_enabled"`` -> QG_ACTOR_EN), a KeyError otherwise."""
    for p in module_params():
        if p.field == field:
            return p
    raise KeyError(f"no PX4 parameter of the module fills {field!r}")


def param_names() -> tuple[str, ...]:
    """The PX4 names of :func:`module_params`, in order."""
    return tuple(p.name for p in module_params())
