"""C printer: one statement per SSA operation, in double (host) or float (Cortex-M4F target).

The float flavour calls only the single-precision C99 functions (``sinf``, ``fmaxf``, ...) and prints
every literal with an ``f`` suffix, so nothing is promoted to double (no ``__aeabi_d*`` on the
target).  Comparisons and logic yield 1 or 0 of the scalar type through ``?:`` (no int-to-float
conversion).  Inputs are read through caller-supplied accessor expressions (array elements or struct
fields) and every output is written after the whole computation, so an output may alias an input.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from quadgen.codegen.ir import CONST, INPUT, FunctionIR
from quadgen.codegen.literals import double_literal, float_literal
from quadgen.codegen.ops import UnsupportedOpError
from quadgen.codegen.regalloc import allocate


@dataclass(frozen=True)
class CScalar:
    """The C scalar flavour: its type, its literal printer and the names of its math functions."""

    ctype: str
    literal: Callable[[float], str]
    fsuffix: str = ""
    renames: tuple[tuple[str, str], ...] = ()

    def function(self, name: str) -> str:
        """C name of math function ``name`` (``sin`` -> ``sinf`` for float)."""
        return dict(self.renames).get(name, name + self.fsuffix)


#: Host double: C99 <math.h>, with fmin/fmax inlined (quadgen_fmin/quadgen_fmax, same NaN rules,
#: defined in the host template) instead of library calls.
DOUBLE = CScalar("double", double_literal, "", (("fmin", "quadgen_fmin"), ("fmax", "quadgen_fmax")))
#: Target float: only the single-precision C99 functions, every literal float.
FLOAT = CScalar("float", float_literal, "f")

#: Operations printed as a call of the C99 math function of the same name.
MATH_CALLS: frozenset[str] = frozenset({
    "sqrt", "exp", "log", "pow", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh",
    "tanh", "fabs", "fmin", "fmax", "floor", "ceil", "fmod", "copysign", "hypot", "log1p", "expm1",
})
_CMP = "({a} %s {b}) ? {one} : {zero}"
_TEMPLATES: dict[str, str] = {
    "add": "{a} + {b}", "sub": "{a} - {b}", "mul": "{a} * {b}", "div": "{a} / {b}", "neg": "-{a}",
    "sq": "{a} * {a}", "twice": "{a} + {a}", "inv": "{one} / {a}",
    "sign": "({a} < {zero}) ? -{one} : (({a} > {zero}) ? {one} : {a})",
    "lt": _CMP % "<", "le": _CMP % "<=", "eq": _CMP % "==", "ne": _CMP % "!=",
    "not": "({a} == {zero}) ? {one} : {zero}",
    "and": "({a} != {zero} && {b} != {zero}) ? {one} : {zero}",
    "or": "({a} != {zero} || {b} != {zero}) ? {one} : {zero}",
    "if_else_zero": "({a} != {zero}) ? {b} : {zero}",
}


@dataclass(frozen=True)
class CCode:
    """Printed body: declarations, statements, and the C expression of each output element."""

    declarations: tuple[str, ...]
    statements: tuple[str, ...]
    results: dict[tuple[int, int], str]
    registers: int

    def result(self, port: int, nz: int) -> str:
        """C expression holding output ``port`` element ``nz`` once the statements have run."""
        return self.results[(port, nz)]


def _declarations(ctype: str, names: list[str], width: int = 96) -> tuple[str, ...]:
    lines: list[str] = []
    line = ""
    for name in names:
        if line and len(line) + len(name) + 2 > width:
            lines.append(f"{ctype} {line};")
            line = ""
        line = f"{line}, {name}" if line else name
    if line:
        lines.append(f"{ctype} {line};")
    return tuple(lines)


def print_c(ir: FunctionIR, scalar: CScalar, input_expr: Callable[[int, int], str], prefix: str = "w") -> CCode:
    """Print ``ir`` as C statements over registers ``{prefix}0..``; inputs come from ``input_expr``."""
    nodes = ir.nodes
    pinned = [r.value for r in ir.results]
    alloc = allocate(ir, lambda v: nodes[v].op not in (INPUT, CONST), pinned)
    users = ir.uses()
    outputs = set(pinned)
    one, zero = scalar.literal(1.0), scalar.literal(0.0)

    def atom(v: int) -> str:
        node = nodes[v]
        if node.op == INPUT:
            return input_expr(node.port, node.nz)
        if node.op == CONST:
            s = scalar.literal(node.value)
            return f"({s})" if s.startswith("-") else s
        return f"{prefix}{alloc.register[v]}"

    statements: list[str] = []
    for k, node in enumerate(nodes):
        if node.op in (INPUT, CONST) or (not users[k] and k not in outputs):
            continue
        args = [atom(a) for a in node.args]
        if node.op in MATH_CALLS:
            expr = f"{scalar.function(node.op)}({', '.join(args)})"
        elif node.op in _TEMPLATES:
            expr = _TEMPLATES[node.op].format(a=args[0], b=args[1] if len(args) > 1 else "", one=one, zero=zero)
        else:
            raise UnsupportedOpError(f"{ir.name}: the C printer has no rule for {node.op!r}")
        statements.append(f"{atom(k)} = {expr};")
    results = {(r.port, r.nz): atom(r.value) for r in ir.results}
    names = [f"{prefix}{i}" for i in range(alloc.count)]
    return CCode(_declarations(scalar.ctype, names), tuple(statements), results, alloc.count)
