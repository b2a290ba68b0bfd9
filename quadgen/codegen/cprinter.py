"""C printer: one statement per SSA operation, in double (host) or float (Cortex-M4F target).

The float flavour calls only the single-precision C99 functions (``sinf``, ``fmaxf``, ...) and prints
every literal with an ``f`` suffix, so nothing is promoted to double (no ``__aeabi_d*`` on the
target).  A comparison or logic value that is only ever a condition (of ``if_else_zero``, ``not``,
``and``, ``or``) lives in an ``int`` register (``b0``, ``b1``, ...: 0 or 1, C's own result of ``<``,
``&&``, ...); one that is also arithmetic or an output is 1 or 0 of the scalar type through ``?:``
(no int-to-float conversion).  Either way the values are CasADi's exactly (a NaN is true, as in
C++); int conditions cost the Cortex-M4F less code than float ones (the controller object 12.5 kB
instead of 14.8 kB with arm-none-eabi-gcc -Os).  Inputs are read through caller-supplied accessor
expressions (array elements or struct fields) and every output is written after the whole
computation, so an output may alias an input.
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
#: Logic operations whose value is 0 or 1, and their C operators on int conditions.
_LOGIC_C: dict[str, str] = {"lt": "<", "le": "<=", "eq": "==", "ne": "!="}
_LOGIC: frozenset[str] = frozenset({*_LOGIC_C, "not", "and", "or"})


def _condition_only(ir: FunctionIR, users: list[list[int]], outputs: set[int]) -> list[bool]:
    """Per value: a comparison or logic result read only as a condition (never an output, never
    arithmetic), which the printer keeps in an int register."""
    nodes = ir.nodes

    def as_condition(u: int, v: int) -> bool:
        n = nodes[u]
        return n.op in ("not", "and", "or") or (n.op == "if_else_zero" and n.args[0] == v and n.args[1] != v)

    return [n.op in _LOGIC and k not in outputs and bool(users[k]) and all(as_condition(u, k) for u in users[k])
            for k, n in enumerate(nodes)]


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
    """Print ``ir`` as C statements over registers ``{prefix}0..`` (and int conditions ``b0..``); inputs
    come from ``input_expr``."""
    nodes = ir.nodes
    pinned = [r.value for r in ir.results]
    users = ir.uses()
    outputs = set(pinned)
    is_bool = _condition_only(ir, users, outputs)
    alloc = allocate(ir, lambda v: nodes[v].op not in (INPUT, CONST) and not is_bool[v], pinned)
    bools = allocate(ir, lambda v: is_bool[v], pinned)
    one, zero = scalar.literal(1.0), scalar.literal(0.0)

    def atom(v: int) -> str:
        node = nodes[v]
        if node.op == INPUT:
            return input_expr(node.port, node.nz)
        if node.op == CONST:
            s = scalar.literal(node.value)
            return f"({s})" if s.startswith("-") else s
        return f"b{bools.register[v]}" if is_bool[v] else f"{prefix}{alloc.register[v]}"

    def condition(v: int) -> str:
        return atom(v) if is_bool[v] else f"{atom(v)} != {zero}"

    def logic(node) -> str:
        """The C int expression of a logic node."""
        if node.op in _LOGIC_C:
            return f"{atom(node.args[0])} {_LOGIC_C[node.op]} {atom(node.args[1])}"
        if node.op == "not":
            return f"!({condition(node.args[0])})"
        joint = " && " if node.op == "and" else " || "
        return joint.join(f"({condition(a)})" if not is_bool[a] else condition(a) for a in node.args)

    statements: list[str] = []
    for k, node in enumerate(nodes):
        if node.op in (INPUT, CONST) or (not users[k] and k not in outputs):
            continue
        args = [atom(a) for a in node.args]
        if is_bool[k]:
            expr = logic(node)
        elif node.op in MATH_CALLS:
            expr = f"{scalar.function(node.op)}({', '.join(args)})"
        elif node.op in ("not", "and", "or") or (node.op == "if_else_zero" and is_bool[node.args[0]]):
            expr = (f"({logic(node)}) ? {one} : {zero}" if node.op != "if_else_zero"
                    else f"{atom(node.args[0])} ? {args[1]} : {zero}")
        elif node.op in _TEMPLATES:
            expr = _TEMPLATES[node.op].format(a=args[0], b=args[1] if len(args) > 1 else "", one=one, zero=zero)
        else:
            raise UnsupportedOpError(f"{ir.name}: the C printer has no rule for {node.op!r}")
        statements.append(f"{atom(k)} = {expr};")
    results = {(r.port, r.nz): atom(r.value) for r in ir.results}
    names = [f"{prefix}{i}" for i in range(alloc.count)]
    declarations = _declarations(scalar.ctype, names) + _declarations("int", [f"b{i}" for i in range(bools.count)])
    return CCode(declarations, tuple(statements), results, alloc.count + bools.count)
