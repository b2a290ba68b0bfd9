"""A small SSA intermediate form of one CasADi SX function, walked once from its algorithm.

``lower(f)`` re-expresses ``f`` densely (optionally through ``casadi.cse``, which only merges equal
subexpressions and so leaves every result bit-identical), then reads its instruction list
(``n_instructions``/``instruction_id``/``instruction_input``/``instruction_output``/
``instruction_constant``).  CasADi reuses work registers; the walk renames them so that every node
defines one value, its index.  Inputs and constants are nodes too (interned: one node per input
element and per constant bit pattern), ``OP_ASSIGN`` disappears, equal (op, args) nodes are merged,
and each output element refers to the value that defines it.  Every printer consumes this form.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import casadi as ca

from quadgen.codegen.ops import op_spec

INPUT = "input"
CONST = "const"


@dataclass(frozen=True)
class Port:
    """A named dense input or output vector."""

    name: str
    size: int


@dataclass(frozen=True)
class Node:
    """One SSA value: an input element, a constant, or an elementwise operation on earlier values."""

    op: str
    args: tuple[int, ...] = ()
    value: float = 0.0            # for CONST
    port: int = -1                # for INPUT: input index
    nz: int = -1                  # for INPUT: element


@dataclass(frozen=True)
class Result:
    """Output element ``outputs[port][nz]`` is value ``value``."""

    port: int
    nz: int
    value: int


@dataclass(frozen=True)
class FunctionIR:
    """One function: ports, SSA nodes in evaluation order, and where each output element comes from."""

    name: str
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    nodes: tuple[Node, ...]
    results: tuple[Result, ...]

    def input_index(self, name: str) -> int:
        """Index of the input called ``name``."""
        for i, p in enumerate(self.inputs):
            if p.name == name:
                return i
        raise KeyError(f"{self.name} has no input {name!r}")

    def uses(self) -> list[list[int]]:
        """For each value, the nodes that read it (in order)."""
        users: list[list[int]] = [[] for _ in self.nodes]
        for k, node in enumerate(self.nodes):
            for a in node.args:
                users[a].append(k)
        return users

    def op_count(self) -> int:
        """Number of operation nodes (neither input nor constant)."""
        return sum(1 for n in self.nodes if n.op not in (INPUT, CONST))


def _const_key(v: float) -> bytes:
    return struct.pack("<d", v)


def prepare(f: ca.Function, cse: bool = True) -> ca.Function:
    """``f`` with dense outputs and, if ``cse``, common subexpressions merged (same arithmetic)."""
    ins = f.sx_in()
    outs = [ca.densify(o) for o in f.call(ins)]
    if cse:
        outs = ca.cse(outs)
    return ca.Function(f.name(), ins, outs, f.name_in(), f.name_out())


def lower(f: ca.Function, cse: bool = True) -> FunctionIR:
    """Walk the SX algorithm of ``f`` once into a :class:`FunctionIR`."""
    if not f.is_a("SXFunction"):
        raise TypeError(f"{f.name()}: code generation needs an SX function, got {f.class_name()}")
    g = prepare(f, cse)
    name = g.name()
    for i in range(g.n_in()):
        if not g.sparsity_in(i).is_dense() or g.size2_in(i) != 1:
            raise ValueError(f"{name}: input {g.name_in(i)} must be a dense column vector")
    nodes: list[Node] = []
    interned: dict[object, int] = {}
    work: dict[int, int] = {}
    results: list[Result] = []

    def intern(key: object, node: Node) -> int:
        if key not in interned:
            interned[key] = len(nodes)
            nodes.append(node)
        return interned[key]

    for k in range(g.n_instructions()):
        code = g.instruction_id(k)
        i_in, i_out = g.instruction_input(k), g.instruction_output(k)
        if code == ca.OP_INPUT:
            work[i_out[0]] = intern((INPUT, i_in[0], i_in[1]), Node(INPUT, port=i_in[0], nz=i_in[1]))
        elif code == ca.OP_OUTPUT:
            results.append(Result(i_out[0], i_out[1], work[i_in[0]]))
        elif code == ca.OP_CONST:
            v = float(g.instruction_constant(k))
            work[i_out[0]] = intern((CONST, _const_key(v)), Node(CONST, value=v))
        elif code == ca.OP_ASSIGN:
            work[i_out[0]] = work[i_in[0]]
        else:
            spec = op_spec(code, name)
            args = tuple(work[a] for a in i_in[: spec.arity])
            work[i_out[0]] = intern((spec.name, args), Node(spec.name, args))
    outputs = tuple(Port(g.name_out(i), g.nnz_out(i)) for i in range(g.n_out()))
    seen = {(r.port, r.nz) for r in results}
    missing = [(o.name, j) for i, o in enumerate(outputs) for j in range(o.size) if (i, j) not in seen]
    if missing:
        raise ValueError(f"{name}: output elements never written: {missing}")
    results.sort(key=lambda r: (r.port, r.nz))
    return FunctionIR(
        name=name,
        inputs=tuple(Port(g.name_in(i), g.nnz_in(i)) for i in range(g.n_in())),
        outputs=outputs,
        nodes=tuple(nodes),
        results=tuple(results),
    )
