"""Lane-parallel C printer (host double): one SSA operation on LANES vehicles at once.

Uses GCC/Clang vector extensions (``quadgen_v``: LANES doubles) so the arithmetic of the batch
kernel runs in SIMD registers.  Every lane does the same IEEE operations in the same order as the
scalar printer (selections by bit masks instead of ``?:``); the transcendental functions are the C99
scalar ones called lane by lane, except sin and cos, which the template may map to glibc's vector
libm (``QUADGEN_V_SIN``/``QUADGEN_V_COS``; within 3 ulp).  Only local vector variables are used in
the kernel body.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from quadgen.codegen.cprinter import MATH_CALLS
from quadgen.codegen.ir import CONST, INPUT, FunctionIR
from quadgen.codegen.literals import double_literal
from quadgen.codegen.ops import UnsupportedOpError
from quadgen.codegen.regalloc import allocate

LANES = 4
_ZERO, _ONES = "QUADGEN_V(0.0)", "QUADGEN_ONE_BITS"
_MASKED = "(quadgen_v)(({m}) & " + _ONES + ")"
_TEMPLATES: dict[str, str] = {
    "add": "{a} + {b}", "sub": "{a} - {b}", "mul": "{a} * {b}", "div": "{a} / {b}", "neg": "-{a}",
    "sq": "{a} * {a}", "twice": "{a} + {a}", "inv": "QUADGEN_V(1.0) / {a}",
    "fabs": "(quadgen_v)((quadgen_m){a} & QUADGEN_ABS_BITS)",
    "fmin": "QUADGEN_SEL(({a} < {b}) | ({b} != {b}), {a}, {b})",
    "fmax": "QUADGEN_SEL(({a} > {b}) | ({b} != {b}), {a}, {b})",
    "sign": "QUADGEN_SEL({a} < " + _ZERO + ", QUADGEN_V(-1.0), QUADGEN_SEL({a} > " + _ZERO
            + ", QUADGEN_V(1.0), {a}))",
    "lt": _MASKED.format(m="{a} < {b}"), "le": _MASKED.format(m="{a} <= {b}"),
    "eq": _MASKED.format(m="{a} == {b}"), "ne": _MASKED.format(m="{a} != {b}"),
    "not": _MASKED.format(m="{a} == " + _ZERO),
    "and": _MASKED.format(m="({a} != " + _ZERO + ") & ({b} != " + _ZERO + ")"),
    "or": _MASKED.format(m="({a} != " + _ZERO + ") | ({b} != " + _ZERO + ")"),
    "if_else_zero": "(quadgen_v)(({a} != " + _ZERO + ") & (quadgen_m){b})",
}
#: Calls done lane by lane (fabs/fmin/fmax have exact mask forms above).
_LANE_CALLS = MATH_CALLS - {"fabs", "fmin", "fmax"}
#: Calls printed as QUADGEN_V_SIN(v) etc.: the template maps them to a vector libm (glibc libmvec,
#: within 3 ulp of sin/cos) where the build has one, else to the scalar function lane by lane.
_MACRO_CALLS = frozenset({"sin", "cos"})


@dataclass(frozen=True)
class VectorCode:
    """Printed lane kernel: declarations, input loads, statements, output stores."""

    declarations: tuple[str, ...]
    loads: tuple[str, ...]
    statements: tuple[str, ...]
    stores: tuple[str, ...]


def print_c_vector(
    ir: FunctionIR, input_lane: Callable[[int, int, int], str], output_lane: Callable[[int, int, int], str]
) -> VectorCode:
    """Print ``ir`` over LANES vehicles; ``input_lane(port, nz, lane)`` / ``output_lane(...)`` are C lvalues."""
    nodes = ir.nodes
    pinned = [r.value for r in ir.results]
    alloc = allocate(ir, lambda v: nodes[v].op not in (INPUT, CONST), pinned)
    users = ir.uses()
    outputs = set(pinned)
    used_inputs = sorted({(n.port, n.nz) for n in nodes if n.op == INPUT})
    loads = []
    for port, nz in used_inputs:
        lanes = ", ".join(input_lane(port, nz, lane) for lane in range(LANES))
        loads.append(f"const quadgen_v i{port}_{nz} = (quadgen_v){{{lanes}}};")

    def atom(v: int) -> str:
        node = nodes[v]
        if node.op == INPUT:
            return f"i{node.port}_{node.nz}"
        if node.op == CONST:
            return f"QUADGEN_V({double_literal(node.value)})"
        return f"v{alloc.register[v]}"

    def lane_atom(v: int, lane: int) -> str:
        node = nodes[v]
        if node.op == CONST:
            s = double_literal(node.value)
            return f"({s})" if s.startswith("-") else s
        return f"{atom(v)}[{lane}]"

    statements: list[str] = []
    for k, node in enumerate(nodes):
        if node.op in (INPUT, CONST) or (not users[k] and k not in outputs):
            continue
        dst = atom(k)
        if node.op in _MACRO_CALLS:
            statements.append(f"{dst} = QUADGEN_V_{node.op.upper()}({atom(node.args[0])});")
            continue
        if node.op in _LANE_CALLS:
            lanes = ", ".join(
                f"{node.op}({', '.join(lane_atom(a, lane) for a in node.args)})" for lane in range(LANES)
            )
            statements.append(f"{dst} = (quadgen_v){{{lanes}}};")
            continue
        if node.op not in _TEMPLATES:
            raise UnsupportedOpError(f"{ir.name}: the vector C printer has no rule for {node.op!r}")
        args = [atom(a) for a in node.args]
        statements.append(f"{dst} = {_TEMPLATES[node.op].format(a=args[0], b=args[-1])};")
    stores = []
    for r in ir.results:
        src = atom(r.value)
        for lane in range(LANES):
            value = lane_atom(r.value, lane) if nodes[r.value].op == CONST else f"{src}[{lane}]"
            stores.append(f"{output_lane(r.port, r.nz, lane)} = {value};")
    names = [f"v{i}" for i in range(alloc.count)]
    decls = [f"quadgen_v {', '.join(names[i:i + 12])};" for i in range(0, len(names), 12)]
    return VectorCode(tuple(decls), tuple(loads), tuple(statements), tuple(stores))
