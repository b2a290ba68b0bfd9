"""Template contexts of the C backends: host double (templates/c/host) and target float
(templates/c/quadgen_controller.*.j2 and the host-side float shim)."""

from __future__ import annotations

import math
import re
import struct
from typing import Any

from quadgen.codegen.cprinter import DOUBLE, FLOAT, CCode, print_c
from quadgen.codegen.cvector import LANES, print_c_vector
from quadgen.codegen.ir import FunctionIR
from quadgen.codegen.literals import float_literal
from quadgen.model.dynamics import FINITE_BOUND
from quadgen.model.layout import INTEGRAL_GAINS, MEMORY_KINDS, N_MEMORY, N_OBS

#: C struct of each target input / in-out port: (port name, type, argument name, layout).
TARGET_STRUCTS: tuple[tuple[str, str, str, str], ...] = (
    ("P", "quadgen_params_t", "params", "PARAMS"),
    ("gains", "quadgen_gains_t", "gains", "GAINS"),
    ("x_meas", "quadgen_measurement_t", "meas", "STATE"),
    ("ref", "quadgen_reference_t", "ref", "REF"),
    ("ctrl_state", "quadgen_ctrl_state_t", "state", "CTRL_STATE"),
)
_PWM = re.compile(r"^pwm(\d+)$")


def _used_inputs(ir: FunctionIR) -> set[int]:
    return {n.port for n in ir.nodes if n.op == "input"}


def host_function(ir: FunctionIR) -> dict[str, Any]:
    """One double function over plain arrays: ``in[k]`` read, ``out[k]`` written at the end."""
    code = print_c(ir, DOUBLE, lambda port, nz: f"{ir.inputs[port].name}[{nz}]")
    used = _used_inputs(ir)
    vec = print_c_vector(
        ir,
        lambda port, nz, lane: f"{ir.inputs[port].name}[{nz}]" if lane == 0
        else f"{ir.inputs[port].name}[{lane}u * qg_s{port} + {nz}u]",
        lambda port, nz, lane: f"{ir.outputs[port].name}[{lane * ir.outputs[port].size + nz}]",
    )
    return {
        "name": ir.name,
        "inputs": [{"name": p.name, "size": p.size} for p in ir.inputs],
        "outputs": [{"name": p.name, "size": p.size} for p in ir.outputs],
        "unused": [p.name for i, p in enumerate(ir.inputs) if i not in used],
        "declarations": list(code.declarations),
        "statements": list(code.statements),
        "writes": [
            f"{ir.outputs[r.port].name}[{r.nz}] = {code.result(r.port, r.nz)};" for r in ir.results
        ],
        "lanes": {
            "declarations": list(vec.declarations), "loads": list(vec.loads),
            "statements": list(vec.statements), "stores": list(vec.stores),
            "strides_used": sorted({i for i, p in enumerate(ir.inputs) if i in used}),
        },
    }


def host_context(irs: dict[str, FunctionIR], manifest: dict[str, Any]) -> dict[str, Any]:
    """Context of the host templates: every registry function, double, with a batch entry point."""
    return {"functions": [host_function(ir) for ir in irs.values()], "lanes": LANES}


def _aux_fields(manifest: dict[str, Any]) -> list[dict[str, Any]]:
    """How each aux element lands in quadgen_output_t: a named field, pwm[i] or a status bit."""
    flags = manifest["status_flags"]
    out = []
    for name in manifest["layouts"]["AUX"]:
        m = _PWM.match(name)
        if m:
            out.append({"name": name, "kind": "pwm", "member": f"pwm[{int(m.group(1)) - 1}]"})
        elif name in flags:
            out.append({"name": name, "kind": "flag", "member": flags[name]})
        else:
            out.append({"name": name, "kind": "field", "member": name})
    return out


def _controller(ir: FunctionIR, manifest: dict[str, Any]) -> dict[str, Any]:
    layouts = manifest["layouts"]
    by_port = {port: (arg, layouts[lay]) for port, _, arg, lay in TARGET_STRUCTS}
    expected = [p for p, *_ in TARGET_STRUCTS]
    if sorted(p.name for p in ir.inputs) != sorted(expected):
        raise ValueError(f"controller_step inputs {[p.name for p in ir.inputs]} are not {expected}")

    def access(port: int, nz: int) -> str:
        arg, fields = by_port[ir.inputs[port].name]
        return f"{arg}->{fields[nz]}"

    code = print_c(ir, FLOAT, access)
    aux = _aux_fields(manifest)
    writes: list[str] = []
    flags: list[tuple[str, str]] = []
    for r in ir.results:
        port, value = ir.outputs[r.port].name, code.result(r.port, r.nz)
        if port == "ctrl_state_next":
            writes.append(f"state->{layouts['CTRL_STATE'][r.nz]} = {value};")
        elif port == "T":
            writes.append(f"out->T[{r.nz}] = {value};")
        elif port == "aux":
            a = aux[r.nz]
            if a["kind"] == "flag":
                flags.append((a["member"], value))
            else:
                writes.append(f"out->{a['member']} = {value};")
        else:
            raise ValueError(f"controller_step: no C destination for output {port}")
    status = " |\n                  ".join(f"(({v} > 0.5f) ? {m} : 0u)" for m, v in flags) or "0u"
    writes.append(f"out->status = {status};")
    return {"declarations": list(code.declarations), "statements": list(code.statements), "writes": writes,
            "registers": code.registers}


def _struct_function(ir: FunctionIR, manifest: dict[str, Any]) -> dict[str, Any]:
    """A function of the target structs (TARGET_STRUCTS) writing a plain float array per output."""
    layouts = manifest["layouts"]
    by_port = {port: (arg, layouts[lay]) for port, _, arg, lay in TARGET_STRUCTS}

    def access(port: int, nz: int) -> str:
        arg, fields = by_port[ir.inputs[port].name]
        return f"{arg}->{fields[nz]}"

    code = print_c(ir, FLOAT, access)
    writes = [f"{ir.outputs[r.port].name}[{r.nz}] = {code.result(r.port, r.nz)};" for r in ir.results]
    return {"declarations": list(code.declarations), "statements": list(code.statements), "writes": writes}


def _mixed_function(ir: FunctionIR, manifest: dict[str, Any]) -> dict[str, Any]:
    """A function whose inputs are target structs (TARGET_STRUCTS) where the port is one, else plain
    float arrays (scalars by value), e.g. the agent's observation."""
    layouts = manifest["layouts"]
    by_port = {port: (arg, layouts[lay]) for port, _, arg, lay in TARGET_STRUCTS}

    def access(port: int, nz: int) -> str:
        p = ir.inputs[port]
        if p.name in by_port:
            arg, fields = by_port[p.name]
            return f"{arg}->{fields[nz]}"
        return p.name if p.size == 1 else f"{p.name}[{nz}]"

    code = print_c(ir, FLOAT, access)
    writes = [f"{ir.outputs[r.port].name}[{r.nz}] = {code.result(r.port, r.nz)};" for r in ir.results]
    return {"declarations": list(code.declarations), "statements": list(code.statements), "writes": writes}


def _gain_law(ir: FunctionIR) -> dict[str, Any]:
    """A function over plain float arrays (scalars by value), e.g. the gain law and the agent guard."""
    def access(port: int, nz: int) -> str:
        p = ir.inputs[port]
        return p.name if p.size == 1 else f"{p.name}[{nz}]"

    code: CCode = print_c(ir, FLOAT, access)
    writes = [f"{ir.outputs[r.port].name}[{r.nz}] = {code.result(r.port, r.nz)};" for r in ir.results]
    return {"declarations": list(code.declarations), "statements": list(code.statements), "writes": writes}


def target_context(irs: dict[str, FunctionIR], manifest: dict[str, Any]) -> dict[str, Any]:
    """Context of the float target templates (controller step, gain law, structs, defaults)."""
    layouts = manifest["layouts"]
    defaults = manifest["defaults"]
    structs = [
        {"port": port, "type": ctype, "arg": arg, "layout": lay, "fields": layouts[lay]}
        for port, ctype, arg, lay in TARGET_STRUCTS
    ]
    aux = _aux_fields(manifest)
    tuned = layouts["TUNED_GAINS"]
    return {
        "structs": structs,
        "aux": aux,
        "aux_fields": [a["name"] for a in aux if a["kind"] == "field"],
        "flags": [a for a in aux if a["kind"] == "flag"],
        "n_pwm": sum(1 for a in aux if a["kind"] == "pwm"),
        "sizes": {**{k: len(v) for k, v in layouts.items()}, "OBS": N_OBS, "OBS_U": N_OBS, "MEMORY": N_MEMORY},
        "memory_kinds": list(MEMORY_KINDS),
        "tuned": tuned,
        "ctrl_fields": layouts["CTRL_STATE"],
        "gains_fields": layouts["GAINS"],
        # The validity rule of params and gains (quadgen_params_valid / quadgen_gains_valid).
        "params_fields": layouts["PARAMS"],
        "integral_gains": list(INTEGRAL_GAINS),
        "half_pi": float_literal(0.5 * math.pi),
        "finite_bound": float_literal(FINITE_BOUND),
        "finite_bound_bits": f"0x{struct.unpack('<I', struct.pack('<f', FINITE_BOUND))[0]:08X}u",
        "param_defaults": [(n, float_literal(v)) for n, v in defaults["params"].items()],
        "gain_defaults": [(n, float_literal(v)) for n, v in defaults["gains"].items()],
        "gain_law_a": float_literal(defaults["gain_law_a"]),
        "controller": _controller(irs["controller_step"], manifest),
        "gain_law": _gain_law(irs["gain_law"]),
        "agent_guard": _gain_law(irs["agent_guard"]),
        "observation_memory": _gain_law(irs["observation_memory"]),
        "outer_filter_rest": _struct_function(irs["outer_filter_rest"], manifest),
        "gains_from_action": _gain_law(irs["gains_from_action"]),
        "observations": [
            {"kind": kind, "names": names, **_mixed_function(irs[f"observation_{kind}"], manifest)}
            for kind, names in manifest["observations"].items()
        ],
    }
