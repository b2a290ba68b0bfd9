"""`quadgen identify FILE.ulg [--out params.toml] [--params BASE] [--from T0 --to T1] [--force] [--json]`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quadgen.io.atomic import write_text
from quadgen.io.cli_options import add_params_option
from quadgen.io.jsonout import dumps
from quadgen.io.outputs import check_output_file
from quadgen.logs import integrity
from quadgen.logs.identify_report import identify_log
from quadgen.logs.segments import Window, add_window_args
from quadgen.model.params import load_params

__all__ = ["identify_main"]


def _text(report: dict[str, Any]) -> str:
    fit, der = report["fit"], report["derived"]
    lines = [f"quadgen identify: {report['file']}, flight {report['segment']['start_s']:.1f}-"
             f"{report['segment']['end_s']:.1f} s, {report['used_s']:.1f} s off the ground in "
             f"{report['windows']} windows"]
    lines += [f"  warning: {w}" for w in report["warnings"]]
    units = report["units"]
    for name, v in fit.items():
        lines.append(f"  {name:20s} {v['value']:11.5g} +- {v['sigma']:.2g}   {units[name]}")
    for name, v in der.items():
        lines.append(f"  {name:20s} {v['value']:11.5g} +- {v['sigma']:.2g}   {units[name]} (base m, l, cD_cL)")
    rms = ", ".join(f"{k} {v:.3g}" for k, v in report["residual_rms"].items())
    r2 = ", ".join(f"{k} {v:.2f}" for k, v in report["r2"].items())
    lines.append(f"  residual RMS         {rms}")
    lines.append(f"  explained (R^2)      {r2}")
    if report.get("params_file"):
        lines.append(f"  wrote {report['params_file']}")
    return "\n".join(lines)


def identify_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen identify`; bad input exits 2 with one line, the output file is checked first."""
    parser = argparse.ArgumentParser(
        prog="quadgen identify",
        description="Fit hover thrust ratio, motor time constant, inertia ratios and drag of quadgen's plant "
                    "to a ULog.")
    parser.add_argument("file", type=Path, help="the flight log (.ulg), logged at the control rate (SDLOG_PROFILE)")
    add_window_args(parser)
    integrity.add_force_arg(parser)
    parser.add_argument("--out", type=Path, help="write the fitted parameters to this TOML file")
    add_params_option(parser, note="the base of the fit: the vehicle's mass, arm and cD_cL")
    parser.add_argument("--window", type=float, default=1.0, help="integration window of the rate residuals, s")
    parser.add_argument("--json", action="store_true", help="print one strict JSON object instead of a table")
    args = parser.parse_args(argv)
    base = load_params(args.params)
    window = Window(args.t_from, args.t_to)
    if args.out is not None:
        check_output_file(args.out)
    report, text = identify_log(args.file, window, base, args.window, refuse_damaged=not args.force)
    if args.out is not None:
        report["params_file"] = str(write_text(args.out, text))
    print(dumps(report) if args.json else _text(report))
    return 0


if __name__ == "__main__":
    sys.exit(identify_main(sys.argv[1:]))
