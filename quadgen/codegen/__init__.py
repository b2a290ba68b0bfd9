"""Code generation from the symbolic model: one SX walk, one printer per backend, jinja2 templates.

``render_all(params)`` gives every generated file as text; ``python -m quadgen.codegen`` writes them
under ``generated/`` (``main(argv)`` is the entry point behind ``make codegen``).
"""

from quadgen.codegen.ir import FunctionIR, lower
from quadgen.codegen.render import collect, render_all

__all__ = ["FunctionIR", "collect", "lower", "render_all"]
