"""The CasADi SX operations quadgen's printers understand, by ``casadi.OP_*`` code.

Each entry maps a CasADi opcode to a canonical name and its arity.  Printers key their own tables on
the canonical name, so adding an operation means one line here and one line per printer.  The
semantics are CasADi's (``casadi/core/calculus.hpp``): ``if_else_zero(c, y) = c == 0 ? 0 : y``,
comparisons and logic return 1.0 or 0.0, ``sign(x) = x < 0 ? -1 : x > 0 ? 1 : x``, ``fmin``/``fmax``
ignore a NaN argument (C99 semantics), ``sq(x) = x*x``, ``twice(x) = 2*x``, ``inv(x) = 1/x``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca


class UnsupportedOpError(ValueError):
    """The SX algorithm holds an operation that no quadgen printer implements."""


@dataclass(frozen=True)
class OpSpec:
    """Canonical name and number of arguments of one elementwise operation."""

    name: str
    arity: int


_TABLE: tuple[tuple[str, str, int], ...] = (
    ("OP_ADD", "add", 2), ("OP_SUB", "sub", 2), ("OP_MUL", "mul", 2), ("OP_DIV", "div", 2),
    ("OP_NEG", "neg", 1), ("OP_SQ", "sq", 1), ("OP_TWICE", "twice", 1), ("OP_INV", "inv", 1),
    ("OP_SQRT", "sqrt", 1), ("OP_EXP", "exp", 1), ("OP_LOG", "log", 1),
    ("OP_POW", "pow", 2), ("OP_CONSTPOW", "pow", 2),
    ("OP_SIN", "sin", 1), ("OP_COS", "cos", 1), ("OP_TAN", "tan", 1),
    ("OP_ASIN", "asin", 1), ("OP_ACOS", "acos", 1), ("OP_ATAN", "atan", 1), ("OP_ATAN2", "atan2", 2),
    ("OP_SINH", "sinh", 1), ("OP_COSH", "cosh", 1), ("OP_TANH", "tanh", 1),
    ("OP_FABS", "fabs", 1), ("OP_FMIN", "fmin", 2), ("OP_FMAX", "fmax", 2),
    ("OP_FLOOR", "floor", 1), ("OP_CEIL", "ceil", 1), ("OP_FMOD", "fmod", 2),
    ("OP_SIGN", "sign", 1), ("OP_COPYSIGN", "copysign", 2), ("OP_HYPOT", "hypot", 2),
    ("OP_LOG1P", "log1p", 1), ("OP_EXPM1", "expm1", 1),
    ("OP_LT", "lt", 2), ("OP_LE", "le", 2), ("OP_EQ", "eq", 2), ("OP_NE", "ne", 2),
    ("OP_NOT", "not", 1), ("OP_AND", "and", 2), ("OP_OR", "or", 2),
    ("OP_IF_ELSE_ZERO", "if_else_zero", 2),
)

#: Elementwise operations by CasADi opcode (OP_INPUT, OP_OUTPUT, OP_CONST, OP_ASSIGN are structural
#: and handled by :mod:`quadgen.codegen.ir`).
OPS: dict[int, OpSpec] = {getattr(ca, code): OpSpec(name, arity) for code, name, arity in _TABLE}

#: Canonical names, in table order.
OP_NAMES: tuple[str, ...] = tuple(dict.fromkeys(name for _, name, _ in _TABLE))

_CODE_NAMES: dict[int, str] = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}


def op_spec(code: int, function: str) -> OpSpec:
    """The spec of opcode ``code``; a clear error naming the op and the function otherwise."""
    try:
        return OPS[code]
    except KeyError:
        name = _CODE_NAMES.get(code, f"opcode {code}")
        raise UnsupportedOpError(
            f"{function}: CasADi operation {name} is not supported by quadgen.codegen "
            f"(supported: {', '.join(OP_NAMES)}); add it to quadgen/codegen/ops.py and to each printer"
        ) from None
