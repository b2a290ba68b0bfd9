"""Gain files: a TOML table ``[gains]`` that sets every gain of the controller it is for.

The controller is the parameter file's (``--params``, else the paper's): its gains are every name of
``layout.GAINS``, except the velocity loop's integral gains ``kI_z``, ``kI_xy`` where the controller
has none (both 0, the paper's): a file for the paper's controller sets the ten gains of table 4, one
for the cascade controller all twelve.  A file that leaves one out is refused, naming what it set
and what it left out ("sets 9 of the 10 gains ...", as a parameter file's note says "sets N of 46
parameters"): a gain silently taken from the defaults made a file of one gain fly as if it were a
gain set.  Every value is validated like the parameter file itself (positive, finite, known name);
whether the gains are plausible for the controller is :func:`quadgen.model.plausibility.gains_violations`.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import tomli_w

from quadgen.io.atomic import write_text
from quadgen.model import layout
from quadgen.model.gains import gain_law
from quadgen.model.params import Params, ParamsError, params_from_dict, read_toml


def controller_gains(params: Params) -> tuple[str, ...]:
    """The gains a gains file for the controller of ``params`` must set (see the module docstring)."""
    integral = any(getattr(params.gains, n) != 0.0 for n in layout.INTEGRAL_GAINS)
    return tuple(n for n in layout.GAINS if integral or n not in layout.INTEGRAL_GAINS)


def _controller_name(params: Params) -> str:
    return "the paper's controller" if params.source.startswith("<") else f"the controller of {params.source}"


def load_gains(spec: str | Path, params: Params) -> np.ndarray:
    """``"manual"`` or a TOML file -> the full gain vector (layout.GAINS order); ParamsError (one line,
    naming the file) for a file that is malformed or leaves out a gain of the controller."""
    if str(spec) == "manual":
        return params.gains.to_vector()
    path = Path(spec)
    data = read_toml(path, "gains file")
    extra = set(data) - {"gains"}
    if extra or "gains" not in data or not isinstance(data["gains"], dict):
        raise ParamsError(f"{path}: a gains file holds one table [gains]; found {sorted(data) or 'nothing'}")
    base = {name: getattr(params.gains, name) for name in layout.GAINS}
    try:
        merged = params_from_dict({"gains": {**base, **data["gains"]}})
    except ParamsError as exc:
        raise ParamsError(f"{path}: {exc}") from None
    needed = controller_gains(params)
    missing = [n for n in needed if n not in data["gains"]]
    if missing:
        given = len(needed) - len(missing)
        raise ParamsError(f"{path}: sets {given} of the {len(needed)} gains of {_controller_name(params)}; missing "
                          f"{', '.join(missing)} (a gains file gives every gain; --params names the controller)")
    return merged.gains.to_vector()


def save_gains(path: str | Path, gains: np.ndarray, comment: str = "") -> None:
    """Write a gains file atomically (:mod:`quadgen.io.atomic`: a unique temporary file, fsync, rename)."""
    path = Path(path)
    text = tomli_w.dumps({"gains": {n: float(v) for n, v in zip(layout.GAINS, gains, strict=True)}})
    if comment:
        text = "".join(f"# {line}\n" for line in comment.splitlines()) + text

    write_text(path, text)


def action_for_gains(gains: np.ndarray, params: Params, source: str = "gains") -> np.ndarray:
    """The normalised action n of eq (22) that gives ``gains`` (the inverse of the gain law).

    ParamsError when ``gains`` change a gain the agent does not tune (the outer loops, k_P1,z, ...),
    or put a tuned gain outside the +-a box: no action reaches such gains.
    """
    gains = np.asarray(gains, dtype=float).reshape(layout.N_GAINS)
    manual = params.gains.to_vector()
    fixed = [i for i in range(layout.N_GAINS) if i not in layout.TUNED_INDEX]
    changed = [layout.GAINS[i] for i in fixed if not np.isclose(gains[i], manual[i], rtol=1e-9, atol=0.0)]
    if changed:
        raise ParamsError(f"{source}: changes gains the agent does not tune ({', '.join(changed)})")
    tuned = list(layout.TUNED_INDEX)
    a = params.agent.gain_law_a
    # Eq (22) is affine in n inside the box, so its inverse comes from the symbolic law itself:
    # n = (k - k(n=0)) / (k(n=1) - k(n=0)); no second copy of the equation.
    k0 = ca.DM(manual[tuned])
    at_zero = np.asarray(gain_law(k0, ca.DM.zeros(len(tuned)), a)).ravel()
    at_one = np.asarray(gain_law(k0, ca.DM.ones(len(tuned)), a)).ravel()
    n = (gains[tuned] - at_zero) / (at_one - at_zero)
    outside = [layout.GAINS[tuned[j]] for j in range(len(tuned)) if abs(n[j]) > 1.0 + 1e-9]
    if outside:
        raise ParamsError(f"{source}: {', '.join(outside)} outside the +-{a:g} box of eq (22)")
    return np.clip(n, -1.0, 1.0)
