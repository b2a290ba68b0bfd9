"""The gains ``quadgen linearize`` takes: an action of eq (22) (``--action n1,...,n5``) or a gains file,
and its inputs against the plausible envelope (docs/plausibility.md).

A gains file is read as every command reads one (:func:`quadgen.sim.conditions.gains_file.load_gains`: a TOML
table ``[gains]`` that sets every gain of the controller), then checked against the envelope
(:func:`quadgen.model.plausibility.gains_violations`): the five tuned gains inside the gain law's box
k0 (1 +- a) around the controller's manual gains (eq 22), the others within a ratio of the
controller's.  ``--force`` linearises beyond the envelope (with a note per value).  Bad input raises
:class:`quadgen.io.inputs.InputError` (one line).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from quadgen.io.inputs import InputError
from quadgen.model import layout, plausibility
from quadgen.model.params import Params, ParamsError
from quadgen.sim.conditions.gains_file import load_gains

__all__ = ["check_linearize_inputs", "load_gains_file", "parse_action"]


def _note(line: str) -> None:
    print(line, file=sys.stderr)


def parse_action(text: str) -> np.ndarray:
    """``n1,n2,n3,n4,n5`` -> array of 5 finite numbers in [-1, 1] (action order, layout.TUNED_GAINS)."""
    parts = [p.strip() for p in text.replace(" ", ",").split(",") if p.strip()]
    if len(parts) != layout.N_TUNED:
        raise InputError(
            f"--action needs {layout.N_TUNED} comma-separated numbers ({', '.join(layout.TUNED_GAINS)}), "
            f"got {len(parts)}: {text!r}"
        )
    try:
        vals = np.array([float(p) for p in parts])
    except ValueError:
        raise InputError(f"--action: not a list of numbers: {text!r}") from None
    if not np.all(np.isfinite(vals)):
        raise InputError(f"--action: every value must be finite, got {text!r}")
    bad = [f"{layout.TUNED_GAINS[i]} = {vals[i]:g}" for i in range(layout.N_TUNED) if abs(vals[i]) > 1.0]
    if bad:
        raise InputError(f"--action: the action box is [-1, 1]^5; outside it: {', '.join(bad)}")
    return vals


def load_gains_file(path: str | Path, params: Params, force: bool = False) -> np.ndarray:
    """Full gain vector (layout.GAINS) of a gains file for the controller of ``params`` (see the module
    docstring); InputError for a malformed or incomplete file and, unless ``force``, for gains beyond the
    envelope."""
    try:
        gains = load_gains(Path(path), params)
    except ParamsError as exc:
        raise InputError(str(exc)) from None
    plausibility.refuse(plausibility.gains_violations(gains, params), f"gains file {path}", InputError, force,
                        _note)
    return gains


def check_linearize_inputs(params: Params, motor_tau_s: float | None, force: bool = False) -> None:
    """The parameter file and ``--motor-tau`` (None: not given) against the envelope (InputError unless ``force``)."""
    plausibility.refuse(plausibility.params_violations(params), f"--params {params.source}", InputError, force,
                        _note)
    if motor_tau_s is not None:
        plausibility.refuse(plausibility.value_violations("motor_tau", motor_tau_s, "motor time constant"),
                            "--motor-tau", InputError, force, _note)
