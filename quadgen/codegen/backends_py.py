"""Template context of the batched NumPy simulator (templates/python/quadgen_sim.py.j2)."""

from __future__ import annotations

from typing import Any

from quadgen.codegen.ir import FunctionIR
from quadgen.codegen.npprinter import print_numpy
from quadgen.codegen.pyscalar import print_scalar


def unpack(names: tuple[str, ...] | list[str], rhs: str, width: int = 100) -> list[str]:
    """``a, b, c = rhs`` wrapped to ``width`` columns (parenthesised target list when long)."""
    if len(names) == 1:
        return [f"({names[0]},) = {rhs}"]
    one = f"{', '.join(names)} = {rhs}"
    if len(one) <= width:
        return [one]
    lines, line = ["("], "    "
    for name in names:
        if len(line) + len(name) + 2 > width:
            lines.append(line.rstrip())
            line = "    "
        line += f"{name}, "
    lines.append(line.rstrip())
    lines.append(f") = {rhs}")
    return lines


def _wrap_list(name: str, items: tuple[str, ...], width: int = 100) -> list[str]:
    """``name = [a, b, ...]`` wrapped to ``width`` columns."""
    one = f"{name} = [{', '.join(items)}]"
    if len(one) <= width:
        return [one]
    lines, line = [f"{name} = ["], "    "
    for item in items:
        if len(line) + len(item) + 2 > width:
            lines.append(line.rstrip())
            line = "    "
        line += f"{item}, "
    lines += [line.rstrip(), "]"]
    return lines


def _signature(ports: list[dict[str, Any]]) -> str:
    return ", ".join(f"{p['name']} ({p['size']})" for p in ports)


def function_context(ir: FunctionIR, entry: dict[str, Any]) -> dict[str, Any]:
    """Lines of one batched function: input rows, output rows, registers, statements, finals."""
    code = print_numpy(ir)
    batch = [p.name for p, is_p in zip(ir.inputs, code.param_inputs, strict=True) if not is_p]
    prologue = [f"_n = _batch_size({ir.name!r}, ({', '.join(batch)},))"]
    for j, (port, rows) in enumerate(zip(ir.inputs, code.input_rows, strict=True)):
        helper = "_params" if code.param_inputs[j] else "_rows"
        prologue += unpack(rows, f"{helper}({port.name}, {port.size}, _n, {ir.name!r}, {port.name!r})")
    for j, (port, rows) in enumerate(zip(ir.outputs, code.output_rows, strict=True)):
        prologue.append(f"_o{j} = np.empty(({port.size}, _n))")
        prologue += unpack(rows, f"_o{j}")
    if code.registers:
        prologue.append(f"_w = np.empty(({len(code.registers)}, _n))")
        prologue += unpack(code.registers, "_w")
    if code.bool_registers:
        prologue.append(f"_b = np.empty(({len(code.bool_registers)}, _n), dtype=bool)")
        prologue += unpack(code.bool_registers, "_b")
    returns = [f"_o{j}.T" for j in range(len(ir.outputs))]
    scalar = print_scalar(ir)
    one_prologue: list[str] = []
    for port, rows in zip(ir.inputs, code.input_rows, strict=True):
        one_prologue += unpack(rows, port.name)
    one_return = [
        line for j, rows in enumerate(scalar.outputs)
        for line in _wrap_list(f"_r{j}", rows)
    ]
    return {
        "name": ir.name,
        "args": ", ".join(p.name for p in ir.inputs),
        "inputs": entry["inputs"],
        "outputs": entry["outputs"],
        "in_signature": _signature(entry["inputs"]),
        "out_signature": _signature(entry["outputs"]),
        "prologue": prologue,
        "statements": list(code.statements),
        "finals": list(code.finals),
        "returns": returns[0] if len(returns) == 1 else ", ".join(returns),
        "operations": entry["operations"],
        "one_prologue": one_prologue,
        "one_statements": list(scalar.statements),
        "one_return": one_return,
        "one_results": ", ".join(f"_r{j}" for j in range(len(ir.outputs))),
        "specs": ", ".join(f"({p.name}, {p.size}, {p.name!r})" for p in ir.inputs if p.name != "P"),
        "has_p": any(p.name == "P" for p in ir.inputs),
    }


def context(irs: dict[str, FunctionIR], manifest: dict[str, Any]) -> dict[str, Any]:
    """Context of the Python template."""
    entries = {f["name"]: f for f in manifest["functions"]}
    return {"functions": [function_context(ir, entries[name]) for name, ir in irs.items()]}
