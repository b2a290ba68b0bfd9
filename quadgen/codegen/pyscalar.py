"""Plain-Python printer: one vehicle on Python floats, for small batches of the NumPy module.

A ufunc call costs about a microsecond whatever N is, so for a handful of vehicles straight-line
float code is an order of magnitude faster.  The semantics are those of the array code (IEEE
double, the same libm through ``math``, C99 fmin/fmax, ``if_else_zero`` as a conditional
expression); where Python floats would raise instead of returning inf/NaN (division by zero,
``math.sqrt`` of a negative, ``math.sin(inf)``, overflow in ``math.exp``), the generated function
catches ArithmeticError/ValueError and recomputes the batch with the array code.
"""

from __future__ import annotations

from dataclasses import dataclass

from quadgen.codegen.ir import CONST, INPUT, FunctionIR
from quadgen.codegen.literals import double_literal
from quadgen.codegen.npprinter import input_row
from quadgen.codegen.ops import UnsupportedOpError
from quadgen.codegen.regalloc import allocate

_CMP = "(1.0 if {a} %s {b} else 0.0)"
_TEMPLATES: dict[str, str] = {
    "add": "{a} + {b}", "sub": "{a} - {b}", "mul": "{a} * {b}", "div": "{a} / {b}", "neg": "-{a}",
    "sq": "{a} * {a}", "twice": "{a} + {a}", "inv": "1.0 / {a}",
    "sqrt": "_m.sqrt({a})", "exp": "_m.exp({a})", "log": "_m.log({a})", "pow": "_m.pow({a}, {b})",
    "sin": "_m.sin({a})", "cos": "_m.cos({a})", "tan": "_m.tan({a})", "asin": "_m.asin({a})",
    "acos": "_m.acos({a})", "atan": "_m.atan({a})", "atan2": "_m.atan2({a}, {b})",
    "sinh": "_m.sinh({a})", "cosh": "_m.cosh({a})", "tanh": "_m.tanh({a})", "fabs": "abs({a})",
    "fmin": "({a} if ({a} < {b} or {b} != {b}) else {b})",
    "fmax": "({a} if ({a} > {b} or {b} != {b}) else {b})",
    "floor": "float(_m.floor({a}))", "ceil": "float(_m.ceil({a}))", "fmod": "_m.fmod({a}, {b})",
    "sign": "(-1.0 if {a} < 0.0 else (1.0 if {a} > 0.0 else {a}))", "copysign": "_m.copysign({a}, {b})",
    "hypot": "_m.hypot({a}, {b})", "log1p": "_m.log1p({a})", "expm1": "_m.expm1({a})",
    "lt": _CMP % "<", "le": _CMP % "<=", "eq": _CMP % "==", "ne": _CMP % "!=",
    "not": "(1.0 if {a} == 0.0 else 0.0)",
    "and": "(1.0 if ({a} != 0.0 and {b} != 0.0) else 0.0)",
    "or": "(1.0 if ({a} != 0.0 or {b} != 0.0) else 0.0)",
    "if_else_zero": "({b} if {a} != 0.0 else 0.0)",
}


@dataclass(frozen=True)
class ScalarCode:
    """Body of the one-vehicle function: statements and the expression of each output element."""

    statements: tuple[str, ...]
    outputs: tuple[tuple[str, ...], ...]


def print_scalar(ir: FunctionIR) -> ScalarCode:
    """Print ``ir`` for one vehicle on Python floats (inputs named as in the array code)."""
    nodes = ir.nodes
    pinned = [r.value for r in ir.results]
    alloc = allocate(ir, lambda v: nodes[v].op not in (INPUT, CONST), pinned)
    users = ir.uses()
    outputs = set(pinned)

    def atom(v: int) -> str:
        node = nodes[v]
        if node.op == INPUT:
            return input_row(ir.inputs[node.port].name, node.nz)
        if node.op == CONST:
            s = double_literal(node.value)
            return f"({s})" if s.startswith("-") else s
        return f"w{alloc.register[v]}"

    statements = []
    for k, node in enumerate(nodes):
        if node.op in (INPUT, CONST) or (not users[k] and k not in outputs):
            continue
        if node.op not in _TEMPLATES:
            raise UnsupportedOpError(f"{ir.name}: the scalar Python printer has no rule for {node.op!r}")
        args = [atom(a) for a in node.args]
        statements.append(f"{atom(k)} = {_TEMPLATES[node.op].format(a=args[0], b=args[-1])}")
    out: list[list[str]] = [[""] * p.size for p in ir.outputs]
    for r in ir.results:
        out[r.port][r.nz] = atom(r.value)
    return ScalarCode(tuple(statements), tuple(tuple(o) for o in out))
