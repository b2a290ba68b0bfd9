"""`quadgen log FILE.ulg [--from T0 --to T1] [--out DIR] [--force] [--json]`: the paper's metrics on a flight log."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quadgen.io.cli_options import add_params_option
from quadgen.io.jsonout import dumps
from quadgen.io.outputs import check_output_dir
from quadgen.logs import integrity
from quadgen.logs.reader import open_log
from quadgen.logs.report import analyse_log, write_log_outputs
from quadgen.logs.segments import Window, add_window_args
from quadgen.model.params import load_params

__all__ = ["log_main"]


def _segments(segs: list[dict[str, float]]) -> str:
    return ", ".join(f"{s['start_s']:.1f}-{s['end_s']:.1f} s" for s in segs) or "none"


def _text(report: dict[str, Any]) -> str:
    seg = report["segments"]
    lines = [f"quadgen log: {report['log']['file']} ({report['log']['vehicle']}, {report['log']['duration_s']:.1f} s)"]
    lines += [f"  warning: {w}" for w in report["warnings"]]
    lines.append(f"  armed            {_segments(seg['armed'])}  ({seg['armed_s']:.1f} s)")
    lines.append(f"  airborne         {_segments(seg['airborne'])}  ({seg['airborne_s']:.1f} s)")
    a = report["attitude"]
    if a["available"]:
        lines.append(f"  RMSE ||e_eta||   {a['rmse'] * 1e3:8.3f} e-3 rad   max {a['max_err']:.4f} rad at "
                     f"{a['t_max_s']:.2f} s ({a['n_steps']} agent steps of {a['agent_period_s']} s; "
                     f"{a['steps_left_out']} without data)")
        lines.append(f"  bin counts       {a['bin_counts']}   reward (eq 26) {a['reward_sum']:.0f} "
                     f"({a['reward_per_step']:.2f} per step)")
    else:
        lines.append(f"  attitude         not analysed: {a['reason']}")
    p = report["position"]
    if p["available"]:
        lines.append(f"  position error   RMSE {p['rmse_m']:.3f} m (horizontal {p['rmse_horizontal_m']:.3f}, vertical "
                     f"{p['rmse_vertical_m']:.3f}), max {p['max_m']:.3f} m, vs {p['reference']}")
    else:
        lines.append(f"  position         not analysed: {p['reason']}")
    m = report["motors"]
    if m["available"]:
        lines.append(f"  motor saturation {m['share_any'] * 100:.2f} % of {m['samples']} samples "
                     f"(at full {m['share_upper'] * 100:.2f} %, at zero {m['share_lower'] * 100:.2f} %)")
    else:
        lines.append(f"  motors           not analysed: {m['reason']}")
    r = report["reference"]
    if not r["available"]:
        lines.append(f"  reference        not extracted: {r['reason']}")
    for f in report.get("files", []):
        lines.append(f"  wrote {f}")
    return "\n".join(lines)


def log_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen log`; bad input exits 2 with one line (quadgen.cli), outputs checked first."""
    parser = argparse.ArgumentParser(prog="quadgen log", description="The paper's metrics and figures on a PX4 ULog.")
    parser.add_argument("file", type=Path, help="the flight log (.ulg)")
    add_window_args(parser)
    integrity.add_force_arg(parser)
    parser.add_argument("--out", type=Path, help="folder for error_norm.png, position.png and reference.csv")
    add_params_option(parser, note="its agent period sets the eq-26 rate")
    parser.add_argument("--json", action="store_true", help="print one strict JSON object instead of a table")
    args = parser.parse_args(argv)
    params = load_params(args.params)
    window = Window(args.t_from, args.t_to)
    if args.out is not None:
        check_output_dir(args.out)
    log = open_log(args.file)
    integrity.check(log, args.force)
    with integrity.explain(log):
        report, arrays = analyse_log(log, window, params)
    if args.out is not None:
        report["files"] = [str(p) for p in write_log_outputs(args.out, log, report, arrays)]
    print(dumps(report) if args.json else _text(report))
    return 0


if __name__ == "__main__":
    sys.exit(log_main(sys.argv[1:]))
