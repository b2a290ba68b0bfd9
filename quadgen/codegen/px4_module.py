"""Backend of the PX4 module's parameters: ``module.yaml`` (PX4's parameter definitions, which PX4's
Tools/module_config/generate_params.py turns into its parameters) and ``quadgen_px4_params.h`` (the
mapping as data: each parameter's type, kind and the offset of the generated C field it fills, and the
names as an X-macro, which the module's glue turns into PX4's parameter enum and reads with
``param_get`` in one loop), both rendered from the one
description :func:`quadgen.codegen.px4_module_params.module_params`.
"""

from __future__ import annotations

import textwrap

from quadgen.codegen.header import do_not_edit
from quadgen.codegen.px4_module_params import GROUP, KINDS, MODULE_NAME, TARGETS, TYPES, ModuleParam, module_params
from quadgen.codegen.templating import environment

__all__ = ["HEADER", "HEADER_NAME", "HEADER_TEMPLATE", "PX4_SOURCE", "YAML", "YAML_TEMPLATE", "render_params_header",
           "render_px4_module", "yaml_number"]

YAML_TEMPLATE = "px4/module.yaml.j2"
HEADER_TEMPLATE = "c/quadgen_px4_params.h.j2"
#: Where they are written under generated/ (the header beside the rest of the flight C, in its set).
YAML = "px4/module.yaml"
HEADER_NAME = "quadgen_px4_params.h"
HEADER = f"c/{HEADER_NAME}"
#: The source named in their do-not-edit line.
PX4_SOURCE = "the PX4 parameter description quadgen.codegen.px4_module_params (gains, defaults, plausibility of " \
    "quadgen.model)"
#: Width of module.yaml's lines of a long description (the first after ``long: ``, the others continuation
#: lines of the plain scalar, which YAML reads as one line).
_WIDTH = 118
_LONG_FIRST = " " * len("          long: ")
_LONG_INDENT = " " * 12


def yaml_number(v: float) -> str:
    """A number as module.yaml writes it: an int as is, a float as its shortest repr that YAML 1.1 (PyYAML,
    PX4's generators) reads as a float (``1e-05`` has no dot and would be a string: ``1.0e-05``)."""
    if isinstance(v, int):  # bool included
        return str(int(v))
    s = repr(float(v))
    if "e" in s and "." not in s:
        mantissa, exp = s.split("e")
        s = f"{mantissa}.0e{exp}"
    return s


def _long(text: str) -> str:
    lines = textwrap.wrap(text, _WIDTH, initial_indent=_LONG_FIRST, subsequent_indent=_LONG_INDENT,
                          break_long_words=False, break_on_hyphens=False)
    return "\n".join(lines).removeprefix(_LONG_FIRST)


def _yaml_entry(p: ModuleParam) -> dict[str, object]:
    default = int(p.default) if p.type != "float" else float(p.default)
    extras = [(key, value) for key, value in (("min", p.minimum), ("max", p.maximum)) if value is not None]
    if p.unit:
        extras.append(("unit", p.unit))
    extras += [(key, value) for key, value in (("decimal", p.decimal), ("increment", p.increment)) if value is not None]
    return {"name": p.name, "short": p.short, "long": _long(p.long), "type": p.type, "default": yaml_number(default),
            "extras": [(k, v if isinstance(v, str) else yaml_number(v)) for k, v in extras]}


def render_module_yaml() -> str:
    """generated/px4/module.yaml, deterministic byte for byte."""
    return environment().get_template(YAML_TEMPLATE).render(
        header=do_not_edit(YAML_TEMPLATE, PX4_SOURCE), module_name=MODULE_NAME, group=GROUP,
        params=[_yaml_entry(p) for p in module_params()])


def _enum(prefix: str, key: str) -> str:
    return f"QUADGEN_PX4_{prefix}_{key.upper()}"


def render_params_header() -> str:
    """generated/c/quadgen_px4_params.h, deterministic byte for byte."""
    params = module_params()
    structs = {"config": "quadgen_autopilot_config_t", "module": "quadgen_px4_module_params_t"}
    return environment().get_template(HEADER_TEMPLATE).render(
        header=do_not_edit(HEADER_TEMPLATE, PX4_SOURCE),
        types=[(_enum("TYPE", t), i, c) for i, (t, c) in enumerate(TYPES.items())],
        kinds=[(_enum("KIND", k), i, text) for i, (k, text) in enumerate(KINDS.items())],
        targets=[(_enum("TARGET", t), i, structs[t]) for i, t in enumerate(dict.fromkeys(TARGETS.values()))],
        own=[p for p in params if p.target == "module"],
        entries=[{"name": p.name, "type": _enum("TYPE", p.type), "kind": _enum("KIND", p.kind),
                  "target": _enum("TARGET", p.target), "struct": structs[p.target], "field": p.field,
                  "c_type": p.c_type} for p in params])


def render_px4_module() -> dict[str, str]:
    """``{"px4/module.yaml": ..., "c/quadgen_px4_params.h": ...}`` (paths under generated/)."""
    return {YAML: render_module_yaml(), HEADER: render_params_header()}
