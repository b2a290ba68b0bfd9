"""NumPy printer: the SSA form batched over N vehicles, one ufunc call per operation.

Each batched value is an (N,) float64 row; the ufunc writes into a preallocated register row or
directly into its output row (``out=``), so a step allocates almost nothing.  Values that depend only
on the parameters P and constants ("param" values) are plain expressions: scalars when P is shared
(13,), rows when P is given per vehicle (N, 13).  Comparisons and logic write 1.0/0.0 into float
rows, or into bool rows where the value only ever serves as a condition (``if_else_zero``, logic),
which NumPy computes faster; ``if_else_zero`` uses ``np.where`` so that a NaN in the branch not
taken does not leak (CasADi semantics).  fmin/fmax are ``np.fmin``/``np.fmax`` (NaN-ignoring like
C99).  ``out`` is passed positionally (cheaper than the keyword for small N).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from quadgen.codegen.ir import CONST, INPUT, FunctionIR
from quadgen.codegen.literals import double_literal
from quadgen.codegen.ops import UnsupportedOpError
from quadgen.codegen.regalloc import allocate

#: Ufunc (and fixed leading/trailing arguments) of each operation: "{a}"/"{b}" are the operands.
_UFUNC: dict[str, str] = {
    "add": "np.add({a}, {b}", "sub": "np.subtract({a}, {b}", "mul": "np.multiply({a}, {b}",
    "div": "np.divide({a}, {b}", "neg": "np.negative({a}", "sq": "np.multiply({a}, {a}",
    "twice": "np.add({a}, {a}", "inv": "np.divide(1.0, {a}", "sqrt": "np.sqrt({a}",
    "exp": "np.exp({a}", "log": "np.log({a}", "pow": "np.power({a}, {b}", "sin": "np.sin({a}",
    "cos": "np.cos({a}", "tan": "np.tan({a}", "asin": "np.arcsin({a}", "acos": "np.arccos({a}",
    "atan": "np.arctan({a}", "atan2": "np.arctan2({a}, {b}", "sinh": "np.sinh({a}",
    "cosh": "np.cosh({a}", "tanh": "np.tanh({a}", "fabs": "np.absolute({a}", "fmin": "np.fmin({a}, {b}",
    "fmax": "np.fmax({a}, {b}", "floor": "np.floor({a}", "ceil": "np.ceil({a}",
    "fmod": "np.fmod({a}, {b}", "sign": "np.sign({a}", "copysign": "np.copysign({a}, {b}",
    "hypot": "np.hypot({a}, {b}", "log1p": "np.log1p({a}", "expm1": "np.expm1({a}",
    "lt": "np.less({a}, {b}", "le": "np.less_equal({a}, {b}", "eq": "np.equal({a}, {b}",
    "ne": "np.not_equal({a}, {b}", "not": "np.equal({a}, 0.0", "and": "np.logical_and({a}, {b}",
    "or": "np.logical_or({a}, {b}", "lnot": "np.logical_not({a}",
}
_BOOLEAN = frozenset({"lt", "le", "eq", "ne", "not", "and", "or"})
#: (op, argument position) pairs that read their argument as a truth value only.
_CONDITION_USES = frozenset({("if_else_zero", 0), ("not", 0), ("and", 0), ("and", 1), ("or", 0), ("or", 1)})
_WHERE = "np.where({a}, {b}, 0.0)"

CONST_KIND, PARAM_KIND, BATCH_KIND = 0, 1, 2


@dataclass(frozen=True)
class NumpyCode:
    """Printed body of one batched function (see templates/python/quadgen_sim.py.j2)."""

    input_rows: tuple[tuple[str, ...], ...]     # row names of each input
    param_inputs: tuple[bool, ...]              # True where the input is a parameter vector (P)
    output_rows: tuple[tuple[str, ...], ...]    # row names of each output
    registers: tuple[str, ...]
    bool_registers: tuple[str, ...]
    statements: tuple[str, ...]
    finals: tuple[str, ...]                     # output rows written after the computation


def input_row(name: str, nz: int) -> str:
    """Python name of element ``nz`` of input ``name``."""
    return f"i_{name}_{nz}"


def output_row(name: str, nz: int) -> str:
    """Python name of element ``nz`` of output ``name``."""
    return f"o_{name}_{nz}"


def kinds(ir: FunctionIR, param_ports: Collection[str]) -> list[int]:
    """CONST/PARAM/BATCH kind of every value (an operation takes the widest kind of its arguments)."""
    out: list[int] = []
    for node in ir.nodes:
        if node.op == CONST:
            out.append(CONST_KIND)
        elif node.op == INPUT:
            out.append(PARAM_KIND if ir.inputs[node.port].name in param_ports else BATCH_KIND)
        else:
            out.append(max((out[a] for a in node.args), default=CONST_KIND))
    return out


def _truth_values(ir: FunctionIR, kind: list[int], users: list[list[int]], results: set[int]) -> set[int]:
    """Batched comparison/logic values read only as conditions: they live in bool rows."""
    out: set[int] = set()
    for v, node in enumerate(ir.nodes):
        if node.op not in _BOOLEAN or kind[v] != BATCH_KIND or v in results or not users[v]:
            continue
        if all((ir.nodes[u].op, pos) in _CONDITION_USES
               for u in users[v] for pos, a in enumerate(ir.nodes[u].args) if a == v):
            out.add(v)
    return out


def print_numpy(ir: FunctionIR, param_ports: Collection[str] = ("P",)) -> NumpyCode:
    """Print ``ir`` as batched NumPy statements."""
    nodes = ir.nodes
    kind = kinds(ir, param_ports)
    users = ir.uses()
    home: dict[int, str] = {}          # batched op values computed straight into their output row
    for r in ir.results:
        node = nodes[r.value]
        if kind[r.value] == BATCH_KIND and node.op not in (INPUT, CONST) and r.value not in home:
            home[r.value] = output_row(ir.outputs[r.port].name, r.nz)
    results = {r.value for r in ir.results}
    truth = _truth_values(ir, kind, users, results)
    alloc = allocate(
        ir, lambda v: kind[v] == BATCH_KIND and nodes[v].op not in (INPUT, CONST) and v not in home
        and v not in truth
    )
    balloc = allocate(ir, lambda v: v in truth)

    def atom(v: int) -> str:
        node = nodes[v]
        if node.op == INPUT:
            return input_row(ir.inputs[node.port].name, node.nz)
        if node.op == CONST:
            return double_literal(node.value)
        if v in home:
            return home[v]
        if v in truth:
            return f"b{balloc.register[v]}"
        if kind[v] == BATCH_KIND:
            return f"r{alloc.register[v]}"
        return f"s{v}"

    statements: list[str] = []
    for k, node in enumerate(nodes):
        if node.op in (INPUT, CONST) or (not users[k] and k not in home):
            continue
        args = [atom(a) for a in node.args]
        a, b = args[0], args[1] if len(args) > 1 else ""
        dst = atom(k)
        if node.op == "if_else_zero":
            expr = _WHERE.format(a=a, b=b)
            statements.append(f"np.copyto({dst}, {expr})" if k in home else f"{dst} = {expr}")
            continue
        op = "lnot" if node.op == "not" and node.args[0] in truth else node.op
        try:
            call = _UFUNC[op].format(a=a, b=b)
        except KeyError:
            raise UnsupportedOpError(f"{ir.name}: the NumPy printer has no rule for {node.op!r}") from None
        if kind[k] == BATCH_KIND:
            statements.append(f"{call}, {dst})")
        elif node.op in _BOOLEAN:
            statements.append(f"{dst} = {call}) * 1.0")
        else:
            statements.append(f"{dst} = {call})")
    finals = []
    for r in ir.results:
        row = output_row(ir.outputs[r.port].name, r.nz)
        if home.get(r.value) != row:
            finals.append(f"{row}[...] = {atom(r.value)}")
    return NumpyCode(
        input_rows=tuple(tuple(input_row(p.name, j) for j in range(p.size)) for p in ir.inputs),
        param_inputs=tuple(p.name in param_ports for p in ir.inputs),
        output_rows=tuple(tuple(output_row(p.name, j) for j in range(p.size)) for p in ir.outputs),
        registers=tuple(f"r{i}" for i in range(alloc.count)),
        bool_registers=tuple(f"b{i}" for i in range(balloc.count)),
        statements=tuple(statements),
        finals=tuple(finals),
    )
