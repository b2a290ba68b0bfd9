"""Register allocation over the SSA form: few named temporaries, reused as soon as a value dies.

A linear scan in evaluation order: before a node gets its register, the registers of the arguments it
reads for the last time go back on a free stack; the node then takes the most recently freed register
(last in, first out, which keeps the working set small and hot in cache).  Pinned values keep their
register to the end (a C printer writes every output after the computation, so inputs may alias
outputs).  The result is deterministic: it depends on the node order alone.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from quadgen.codegen.ir import FunctionIR


@dataclass(frozen=True)
class Allocation:
    """Register of each stored value (-1 where none) and the number of registers."""

    register: tuple[int, ...]
    count: int


def allocate(ir: FunctionIR, stored: Callable[[int], bool], pinned: Iterable[int] = ()) -> Allocation:
    """Assign registers to the values for which ``stored(v)`` holds."""
    last_use = [-1] * len(ir.nodes)
    for k, node in enumerate(ir.nodes):
        for a in node.args:
            last_use[a] = k
    end = len(ir.nodes)
    for v in pinned:
        last_use[v] = end
    register = [-1] * len(ir.nodes)
    free: list[int] = []
    count = 0
    for k, node in enumerate(ir.nodes):
        for a in dict.fromkeys(node.args):
            if last_use[a] == k and register[a] >= 0:
                free.append(register[a])
        if not stored(k) or last_use[k] < 0:
            continue
        if free:
            register[k] = free.pop()
        else:
            register[k] = count
            count += 1
    return Allocation(tuple(register), count)
