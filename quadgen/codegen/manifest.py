"""The JSON manifest of everything code generation renders (acados style): it drives the templates.

It lists the layouts (quadgen/model/layout.py plus the motor and allocation vectors), the default
parameters and gains, and for each registry function its inputs and outputs (name, size, layout),
its operation count and the backends it is rendered for.  Dumped as ``generated/manifest.json``.
"""

from __future__ import annotations

import json
from typing import Any

from quadgen.codegen.header import do_not_edit
from quadgen.codegen.ir import FunctionIR, Port
from quadgen.model import layout
from quadgen.model.params import Params

DO_NOT_EDIT = do_not_edit(None)

#: Vectors that have no entry in quadgen/model/layout.py.
MOTORS: tuple[str, ...] = ("T1", "T2", "T3", "T4")
ALLOCATION: tuple[str, ...] = ("T_total", "M_p", "M_q", "M_r")

LAYOUTS: dict[str, tuple[str, ...]] = {
    "STATE": layout.STATE, "CTRL_STATE": layout.CTRL_STATE, "REF": layout.REF, "GAINS": layout.GAINS,
    "TUNED_GAINS": layout.TUNED_GAINS, "DIST": layout.DIST, "PARAMS": layout.PARAMS, "AUX": layout.AUX,
    "MOTORS": MOTORS, "ALLOCATION": ALLOCATION, "GUARD_STATE": layout.GUARD_STATE,
}

#: Layout of each port name used in the registry (ports not listed are plain small vectors).
PORT_LAYOUTS: dict[str, str] = {
    "x": "STATE", "x_meas": "STATE", "noise": "STATE", "x_next": "STATE", "x_dot": "STATE",
    "T": "MOTORS", "motors": "MOTORS", "motors_next": "MOTORS", "T_cmd": "MOTORS", "T_next": "MOTORS",
    "T_dot": "MOTORS",
    "d": "DIST", "ctrl_state": "CTRL_STATE", "ctrl_state_next": "CTRL_STATE", "ref": "REF",
    "gains": "GAINS", "P": "PARAMS", "aux": "AUX", "k0": "TUNED_GAINS", "n": "TUNED_GAINS",
    "k": "TUNED_GAINS", "u": "ALLOCATION", "guard_state": "GUARD_STATE", "guard_state_next": "GUARD_STATE",
    "n_eff": "TUNED_GAINS", "manual": "GAINS",
}

#: Backends each function is rendered for ("python" and "host" get every function).
TARGET_FUNCTIONS: tuple[str, ...] = (
    "controller_step", "gain_law", "agent_guard", "outer_filter_rest", "gains_from_action",
) + tuple(f"observation_{kind}" for kind in layout.OBSERVATIONS) + ("observation_memory",)


def port_layout(function: str, port: Port) -> str | None:
    """Layout name of ``port`` (checked against its size), or None for an unnamed vector."""
    name = PORT_LAYOUTS.get(port.name)
    if name is None:
        return None
    if len(LAYOUTS[name]) != port.size:
        raise ValueError(
            f"{function}: port {port.name} has {port.size} elements but layout {name} has "
            f"{len(LAYOUTS[name])} ({', '.join(LAYOUTS[name])}); update quadgen/codegen/manifest.py"
        )
    return name


def _ports(function: str, ports: tuple[Port, ...]) -> list[dict[str, Any]]:
    return [{"name": p.name, "size": p.size, "layout": port_layout(function, p)} for p in ports]


def build_manifest(irs: dict[str, FunctionIR], params: Params) -> dict[str, Any]:
    """The manifest of ``irs`` (registry order) with the defaults of ``params``."""
    functions = []
    for name, ir in irs.items():
        backends = ["python", "host"] + (["target"] if name in TARGET_FUNCTIONS else [])
        functions.append({
            "name": name,
            "inputs": _ports(name, ir.inputs),
            "outputs": _ports(name, ir.outputs),
            "operations": ir.op_count(),
            "parametric": any(p.name == "P" for p in ir.inputs),
            "backends": backends,
        })
    missing = [f for f in TARGET_FUNCTIONS if f not in irs]
    if missing:
        raise ValueError(f"the registry lacks the target functions {missing}")
    return {
        "_generated": DO_NOT_EDIT,
        "generator": "quadgen.codegen",
        "source": "quadgen.model",
        "layouts": {k: list(v) for k, v in LAYOUTS.items()},
        "observations": {k: list(v) for k, v in layout.OBSERVATIONS.items()},
        "defaults": {
            "params": dict(zip(layout.PARAMS, (float(v) for v in params.to_vector()), strict=True)),
            "gains": dict(zip(layout.GAINS, (float(v) for v in params.gains.to_vector()), strict=True)),
            "gain_law_a": float(params.agent.gain_law_a),
            "steps_per_agent": params.steps_per_agent,
        },
        "status_flags": {"saturated": "QUADGEN_STATUS_SATURATED", "bad_input": "QUADGEN_STATUS_BAD_INPUT"},
        "functions": functions,
    }


def dumps(manifest: dict[str, Any]) -> str:
    """Deterministic JSON text (insertion order, 2-space indent, trailing newline)."""
    return json.dumps(manifest, indent=2, allow_nan=False) + "\n"
