"""The parameters a command actually used: which fields a parameter file set, which it left at the
paper's values, and the complete set as a TOML file beside the results.

A parameter file overrides any subset of ``quadgen/data/default_params.toml``; every field it omits
silently takes the paper's value.  :func:`params_note` says so in one line (printed on stderr by each
command that takes ``--params``), :func:`params_summary` gives the same for a JSON report, and
:func:`params_toml` is the full set (written as ``params_used.toml`` / ``params.toml`` with the
outputs), so a result can always be traced to the numbers that produced it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import tomli_w

from quadgen.data import artefacts
from quadgen.model.params import Params, load_params, read_toml

__all__ = ["params_dict", "params_note", "params_summary", "params_toml", "set_and_defaulted"]


def params_dict(params: Params) -> dict[str, Any]:
    """All fields of ``params`` as the nested dict of the TOML layout (no ``source``)."""
    data = dataclasses.asdict(params)
    data.pop("source", None)
    return data


def _flat(data: dict[str, Any], prefix: str = "") -> list[str]:
    out: list[str] = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        out += _flat(value, f"{name}.") if isinstance(value, dict) else [name]
    return out


def set_and_defaulted(params: Params) -> tuple[list[str], list[str]]:
    """(fields the parameter file sets, fields it leaves at the shipped values); both empty lists
    are ([], all) for the defaults."""
    every = _flat(params_dict(load_params()))
    if not _is_file(params):
        return [], every
    given = set(_flat(read_toml(params.source)))
    return [n for n in every if n in given], [n for n in every if n not in given]


def _is_file(params: Params) -> bool:
    return not params.source.startswith("<") and Path(params.source).is_file()


def params_note(params: Params) -> str | None:
    """One line on what a parameter file set and left at the paper's values (None for the defaults, and
    for a complete file: nothing is left to the paper's values)."""
    if not _is_file(params):
        return None
    given, defaulted = set_and_defaulted(params)
    if not defaulted:
        return None
    shown = ", ".join(given[:6]) + (", ..." if len(given) > 6 else "")
    return (f"note: {params.source} sets {len(given)} of {len(given) + len(defaulted)} parameters ({shown}); "
            f"the other {len(defaulted)} keep the paper's values ({artefacts.shown(artefacts.DEFAULT_PARAMS)})")


def params_summary(params: Params) -> dict[str, Any]:
    """``{"source": "defaults"}``, or ``{"source": FILE, "set": [...], "defaulted": [...]}`` for a JSON report."""
    if not _is_file(params):
        return {"source": "defaults"}
    given, defaulted = set_and_defaulted(params)
    return {"source": params.source, "set": given, "defaulted": defaulted}


def params_toml(params: Params) -> str:
    """The complete parameters as TOML (``load_params`` reads it back to equal parameters)."""
    head = (f"# The parameters used: {params.source if _is_file(params) else 'the shipped defaults'}"
            f"{' over the shipped defaults' if _is_file(params) else ''}, every field written out.\n")
    return head + tomli_w.dumps(params_dict(params))
