"""Command lines ``quadgen linearize`` and ``quadgen certify`` (argparse; the main CLI dispatches here).

    quadgen linearize [--gains manual|FILE.toml] [--action n1,n2,n3,n4,n5] [--at hover|forward|banked]
                      [--motor-tau S] [--feedforward] [--save FILE.npz|FILE.mat] [--min-gm DB] [--min-pm DEG]
                      [--no-tau-search] [--plot DIR] [--json] [--params FILE]
    quadgen certify   [--grid K] [--margin-grid K] [--motor-tau S] [--at hover,forward,banked] [--no-lmi]
                      [--no-tau-search] [--require-certificate] [--json] [--params FILE]

Exit codes: 0 success (certify: the sampled check finds every gain vector stable at every trim point,
and with ``--require-certificate`` the Lyapunov certificate holds at every trim point), 1 certify found
an unstable or untrimmable gain vector (or, with ``--require-certificate``, no certificate), 2 bad input
(unreadable parameters or gains file, malformed or out-of-box action, tuned gains outside the +-a box,
unreachable trim, bad grid or motor time constant, an output file that cannot be written).

The gains file and the action: :mod:`quadgen.analysis.linear_inputs`; the reports:
:mod:`quadgen.analysis.linear_report`, :mod:`quadgen.analysis.certify_report`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

from quadgen.analysis.action_box import action_points
from quadgen.analysis.certify import certify
from quadgen.analysis.certify_report import certificate_text
from quadgen.analysis.linear_inputs import check_linearize_inputs, load_gains_file, parse_action
from quadgen.analysis.linear_report import linearize_report, linearize_text
from quadgen.analysis.linearize import gains_from_action
from quadgen.analysis.statespace_io import SaveError, check_output_path
from quadgen.analysis.trim import TRIM_NAMES, TrimError, check_motor_tau
from quadgen.io import jsonout
from quadgen.io.atomic import OutputError
from quadgen.io.cli_options import add_params_option
from quadgen.io.inputs import InputError, OneLineParser, error_line
from quadgen.io.outputs import check_output_dir
from quadgen.model.params import Params, ParamsError, load_params

__all__ = ["certify_main", "linearize_main"]

#: The two commands' names: their parsers' ``prog`` and the start of their one-line errors.
LINEARIZE, CERTIFY = "quadgen linearize", "quadgen certify"
#: Largest grid per action axis ``quadgen certify`` accepts (12^5 = 248832 gain vectors).
MAX_GRID = 12


def _load_params(path: str | None) -> Params:
    try:
        return load_params(path)
    except ParamsError as exc:
        raise InputError(f"--params: {exc}") from None


def _merge_negative_values(argv: list[str], options: tuple[str, ...]) -> list[str]:
    """Let ``--action -1,0,0,0,0`` through argparse (a value that starts with '-')."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok in options and i + 1 < len(argv) and argv[i + 1].startswith("-") and argv[i + 1][1:2].isdigit():
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


# --------------------------------------------------------------------------------------------------
# quadgen linearize


def _motor_tau_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"the motor time constant must be a number of seconds, got {text!r}") from None
    try:
        return check_motor_tau(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _tau(args: argparse.Namespace, params: Params) -> float:
    """--motor-tau, else the vehicle's motor time constant."""
    return params.vehicle.motor_tau_s if args.motor_tau_s is None else args.motor_tau_s


def _nonneg_arg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def _linearize_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=LINEARIZE,
                description="Linearise the discrete closed loop at a trim point: poles, damping, loop margins, "
                            "the largest motor time constant the gains tolerate, the noise gain.")
    p.add_argument("--gains", default="manual",
                   help="'manual' (table 4) or a TOML file with a [gains] table (tuned gains inside the +-a box)")
    p.add_argument("--action", default=None,
                   help="five numbers n1,...,n5 in [-1, 1]: gains by eq (22) around the manual gains")
    p.add_argument("--at", default="hover", choices=("hover", "forward", "banked"), help="trim point")
    p.add_argument("--motor-tau", dest="motor_tau_s", type=_motor_tau_arg, default=None, metavar="S",
                   help="first-order motor time constant in the closed loop, seconds (default: the vehicle's "
                        "[vehicle] motor_tau_s, 0 = no lag in the shipped parameters; PX4 SIH's default is 0.05)")
    p.add_argument("--feedforward", action="store_true",
                   help="trim with the manoeuvre's velocity/acceleration feed-forward in the reference "
                        "(default: zero feed-forward, as the paper's task flies)")
    p.add_argument("--save", default=None, metavar="FILE",
                   help="write A, B, C, D, dt and the state/input/output names to FILE.npz (numpy) or "
                        "FILE.mat (MATLAB)")
    p.add_argument("--min-gm", type=_nonneg_arg, default=None, metavar="DB",
                   help="gain margin the motor-lag search requires on every loop (default 6 dB)")
    p.add_argument("--min-pm", type=_nonneg_arg, default=None, metavar="DEG",
                   help="phase margin the motor-lag search requires on every loop (default 45 deg)")
    p.add_argument("--no-tau-search", action="store_true",
                   help="skip the search for the largest motor time constant (faster)")
    p.add_argument("--plot", default=None, metavar="DIR", help="write Bode, step and pole figures to DIR")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    add_params_option(p)
    p.add_argument("--force", action="store_true",
                   help="linearise inputs beyond the plausible envelope (docs/plausibility.md: gains outside the "
                        "optimiser's box, a motor lag, vehicle or rate beyond it), noting each")
    return p


def linearize_main(argv: Sequence[str] | None = None) -> int:
    """``quadgen linearize``: see the module docstring.  Returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        try:
            args = _linearize_parser().parse_args(_merge_negative_values(argv, ("--action",)))
        except SystemExit as exc:          # --help
            return int(exc.code or 0)
        if args.save is not None:
            check_output_path(args.save)   # before any work
        if args.plot is not None:
            try:
                check_output_dir(args.plot)  # a file where the folder goes, unwritable, full disk
            except OutputError as exc:
                raise InputError(str(exc)) from None
        params = _load_params(args.params)
        check_linearize_inputs(params, args.motor_tau_s, force=args.force)
        if args.action is not None and args.gains != "manual":
            raise InputError("use either --gains FILE or --action, not both (--action scales the manual gains)")
        if args.action is not None:
            gains = gains_from_action(params, parse_action(args.action))
        elif args.gains == "manual":
            gains = params.gains.to_vector()
        else:
            gains = load_gains_file(args.gains, params, force=args.force)
        try:
            rep = linearize_report(params, gains, args.at, args.plot, motor_tau_s=_tau(args, params),
                                   feedforward=args.feedforward, tau_search=not args.no_tau_search,
                                   min_gm_db=args.min_gm, min_pm_deg=args.min_pm, save=args.save)
        except OSError as exc:
            raise InputError(f"cannot write {exc.filename or args.save or args.plot}: "
                             f"{exc.strerror or exc}") from None
    except (InputError, TrimError, SaveError) as exc:
        print(error_line(LINEARIZE, exc), file=sys.stderr)
        return 2
    if args.json:
        print(jsonout.dumps(rep, indent=2))
    else:
        print(linearize_text(rep))
    return 0


# --------------------------------------------------------------------------------------------------
# quadgen certify


def _certify_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=CERTIFY,
                description="Sampled stability check and Lyapunov certificate over the whole action box "
                            "[-1, 1]^5 at every trim point.")
    p.add_argument("--grid", type=int, default=5, metavar="K", help="grid points per action axis (K^5 + 32 vertices)")
    p.add_argument("--margin-grid", type=int, default=None, metavar="K",
                   help="grid for the loop margins (default: the same K)")
    p.add_argument("--motor-tau", dest="motor_tau_s", type=_motor_tau_arg, default=None, metavar="S",
                   help="first-order motor time constant in the closed loop, seconds (default: the vehicle's "
                        "[vehicle] motor_tau_s, 0 = no lag in the shipped parameters)")
    p.add_argument("--at", default=None, metavar="NAMES",
                   help="comma-separated trim points to certify (default: hover,forward,banked)")
    p.add_argument("--no-lmi", action="store_true", help="skip the Lyapunov certificate (the LMI)")
    p.add_argument("--no-tau-search", action="store_true",
                   help="skip the search for the largest motor time constant over the box")
    p.add_argument("--require-certificate", action="store_true",
                   help="exit 1 unless the Lyapunov certificate holds at every trim point")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    add_params_option(p)
    return p


def certify_main(argv: Sequence[str] | None = None) -> int:
    """``quadgen certify``: see the module docstring.  Returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        try:
            args = _certify_parser().parse_args(argv)
        except SystemExit as exc:          # --help
            return int(exc.code or 0)
        params = _load_params(args.params)
        for flag, k in (("--grid", args.grid), ("--margin-grid", args.margin_grid)):
            if k is None:
                continue
            if k > MAX_GRID:
                raise InputError(f"{flag} {k}: {k}^5 = {k**5} gain vectors is more than this tool is meant for "
                                 f"(K <= {MAX_GRID})")
            try:
                action_points(k)
            except ValueError as exc:
                raise InputError(f"{flag}: {exc}") from None
        trims = TRIM_NAMES if args.at is None else tuple(t.strip() for t in args.at.split(",") if t.strip())
        unknown = [t for t in trims if t not in TRIM_NAMES]
        if unknown or not trims:
            raise InputError(f"--at: unknown trim point(s) {', '.join(unknown) or repr(args.at)}: choose from "
                             f"{', '.join(TRIM_NAMES)}")
        t0 = time.perf_counter()
        cert = certify(params, grid=args.grid, margin_grid=args.margin_grid, motor_tau_s=_tau(args, params),
                       lmi=not args.no_lmi, tau_search=not args.no_tau_search, trims=trims)
        seconds = time.perf_counter() - t0
    except (InputError, TrimError) as exc:
        print(error_line(CERTIFY, exc), file=sys.stderr)
        return 2
    if args.json:
        print(jsonout.dumps(cert, indent=2))
    else:
        print(certificate_text(cert, seconds))
    ok = all(c["stable"] for c in cert.values())
    if args.require_certificate:
        ok &= all(c.get("lyapunov", {}).get("certified", False) for c in cert.values())
    return 0 if ok else 1
