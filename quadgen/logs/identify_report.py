"""`quadgen identify` end to end: the fit of a log, its report, and the parameter file it writes.

The parameter file is the base parameters with the fitted vehicle constants.

``[vehicle]`` Tmax, Ixx, Iyy, Izz and motor_tau_s are replaced by the fit (m, l and cD_cL stay the
base values: a flight determines only ratios of them); every other field is the base file's, written
out in full so that ``quadgen codegen --params FILE`` and every ``--params`` option read it as it
is.  What the file format has no field for (the delay, the drag coefficients, the residuals and
uncertainties) is written as comments at its top and in the JSON report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import tomli_w

from quadgen.io.atomic import write_text
from quadgen.logs import integrity
from quadgen.logs.errors import LogError
from quadgen.logs.identify import FIT_UNITS, IdentResult, fit
from quadgen.logs.identify_data import prepare
from quadgen.logs.reader import open_log
from quadgen.logs.segments import Window
from quadgen.model.params import Params, ParamsError, params_from_dict
from quadgen.sim.conditions.params_record import params_dict

__all__ = ["fitted_params", "identify_log", "params_text", "write_params"]


def fitted_params(result: IdentResult, base: Params) -> Params:
    """``base`` with Tmax, Ixx, Iyy, Izz and motor_tau_s from the fit, validated (LogError if
    physically impossible)."""
    data = params_dict(base)
    for key in ("Tmax", "Ixx", "Iyy", "Izz"):
        data["vehicle"][key] = result.derived[key]
    data["vehicle"]["motor_tau_s"] = result.values["motor_tau_s"]
    try:
        return params_from_dict(data, source="quadgen identify")
    except ParamsError as exc:
        raise LogError(f"identify: the fitted vehicle is not a valid parameter set ({exc}); no file written") from None


def params_text(result: IdentResult, base: Params, log_name: str) -> str:
    """The TOML text: comment header with the fit, then the complete parameters."""
    fitted = fitted_params(result, base)
    lines = [
        f"# quadgen identify: the vehicle fitted to {log_name} ({result.used_s:.1f} s of flight, "
        f"{result.samples} samples)",
        f"# over the base parameters {base.source}; m, l and cD_cL are the base values, Tmax, Ixx, Iyy, Izz and "
        "motor_tau_s the fit.",
        "# fit (value +- one standard deviation, cluster-robust; model error not included):",
    ]
    for name, value in result.values.items():
        lines.append(f"#   {name:20s} {value:12.6g} +- {result.sigma[name]:.3g}  {FIT_UNITS[name]}")
    for name, value in result.derived.items():
        lines.append(f"#   {name:20s} {value:12.6g} +- {result.derived_sigma[name]:.3g}  {FIT_UNITS[name]}")
    lines.append("# not fields of this file: drag_xy and drag_z are the plant's drag coefficients (scenarios")
    lines.append("# drag_gyro, wind; a plant file's [plant]), delay_s and bias_* are not modelled.")
    rms = ", ".join(f"{k} {v:.3g}" for k, v in result.residual_rms.items())
    lines.append(f"# residual RMS: {rms} (rad/s for p, q, r; m/s^2 for fx, fy, fz)")
    return "\n".join(lines) + "\n\n" + tomli_w.dumps(params_dict(fitted))


def write_params(path: str | Path, result: IdentResult, base: Params, log_name: str) -> Path:
    """Write the parameter file atomically."""
    return write_text(path, params_text(result, base, log_name))


def identify_log(path: str | Path, window: Window, base: Params, window_s: float = 1.0,
                 refuse_damaged: bool = False) -> tuple[dict[str, Any], str]:
    """(JSON-ready report, parameter-file text) of the fit to the log at ``path`` inside ``window``.

    A corrupt or truncated log is refused with ``refuse_damaged`` (``quadgen identify`` without
    ``--force``), else fitted on what could be read, its damage in the warnings and in any refusal
    (:mod:`quadgen.logs.integrity`).  The text is built (and the fitted vehicle validated) before
    anything is written."""
    if not 0.05 <= window_s <= 10.0:
        raise LogError(f"the integration window must be between 0.05 and 10 s, got {window_s}")
    path = Path(path)
    log = open_log(path)
    integrity.check(log, force=not refuse_damaged)
    with integrity.explain(log):
        data = prepare(log, window.bounds(log), window_s=window_s)
        result = fit(data, base)
    text = params_text(result, base, path.name)
    report = {"file": str(path), "segment": data.segment.to_dict(), "warnings": log.warnings + data.notes,
              "sources": data.sources, "base_params": base.source, **result.to_dict()}
    return report, text
