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

A gains file is a TOML table ``[gains]`` with any of the names of ``layout.GAINS``; missing names keep
the manual gains.  The five tuned gains must lie inside the gain law's box k0 (1 +- a) around the
manual gains (eq 22), the others must be positive.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.model import layout
from quadgen.model.params import Params, ParamsError, load_params

#: Largest grid per action axis ``quadgen certify`` accepts (12^5 = 248832 gain vectors).
MAX_GRID = 12


class InputError(ValueError):
    """Bad command-line input: reported as one line on stderr, exit code 2."""


# --------------------------------------------------------------------------------------------------
# Inputs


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


def load_gains_file(path: str | Path, params: Params) -> np.ndarray:
    """Full gain vector (10) from a TOML file with a ``[gains]`` table (see module docstring)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"gains file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"gains file {path}: cannot read it: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"gains file {path}: not valid TOML: {exc}") from None
    table = data.get("gains")
    if not isinstance(table, dict):
        raise InputError(f"gains file {path}: needs a [gains] table with any of {', '.join(layout.GAINS)}")
    unknown = sorted(set(table) - set(layout.GAINS))
    if unknown:
        raise InputError(f"gains file {path}: unknown gain(s) {', '.join(unknown)} (valid: {', '.join(layout.GAINS)})")
    k0 = params.gains.to_vector()
    k = k0.copy()
    a = params.agent.gain_law_a
    for name, value in table.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
            raise InputError(f"gains file {path}: '{name}' must be a finite number, got {value!r}")
        i = layout.GAINS.index(name)
        value = float(value)
        if not value > 0:
            raise InputError(f"gains file {path}: '{name}' must be positive, got {value!r}")
        if i in layout.TUNED_INDEX:
            lo, hi = k0[i] * (1 - a), k0[i] * (1 + a)
            if not lo * (1 - 1e-12) <= value <= hi * (1 + 1e-12):
                raise InputError(
                    f"gains file {path}: tuned gain '{name}' = {value:g} lies outside the gain law's box "
                    f"[{lo:g}, {hi:g}] = {k0[i]:g} (1 +- {a:g}) around the manual gain (eq 22)"
                )
        k[i] = value
    return k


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


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors become InputError (exit 2 with one clear line)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise InputError(f"{self.prog}: {message}")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def _clean(o: Any) -> Any:
    """Replace non-finite floats by None (strict JSON)."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    return o


def _dump(obj: Any) -> str:
    return json.dumps(_clean(obj), indent=2, default=_json_default, allow_nan=False)


def _fmt(v: float | None, spec: str = ".4f") -> str:
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


# --------------------------------------------------------------------------------------------------
# quadgen linearize


def _motor_tau_arg(text: str) -> float:
    from quadgen.analysis.trim import check_motor_tau

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"the motor time constant must be a number of seconds, got {text!r}") from None
    try:
        return check_motor_tau(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _nonneg_arg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def _linearize_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="quadgen linearize",
                description="Linearise the discrete closed loop at a trim point: poles, damping, loop margins, "
                            "the largest motor time constant the gains tolerate, the noise gain.")
    p.add_argument("--gains", default="manual",
                   help="'manual' (table 4) or a TOML file with a [gains] table (tuned gains inside the +-a box)")
    p.add_argument("--action", default=None,
                   help="five numbers n1,...,n5 in [-1, 1]: gains by eq (22) around the manual gains")
    p.add_argument("--at", default="hover", choices=("hover", "forward", "banked"), help="trim point")
    p.add_argument("--motor-tau", type=_motor_tau_arg, default=0.0, metavar="S",
                   help="first-order motor time constant in the closed loop, seconds (default 0: no lag; "
                        "PX4 SIH's default is 0.05)")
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
    p.add_argument("--params", default=None, metavar="FILE", help="parameter TOML overriding the defaults")
    return p


def linearize_report(params: Params, gains: np.ndarray, at: str, plot_dir: str | None = None,
                     motor_tau: float = 0.0, feedforward: bool = False, tau_search: bool = True,
                     min_gm_db: float | None = None, min_pm_deg: float | None = None,
                     save: str | None = None) -> dict:
    """Everything ``quadgen linearize`` reports, as a JSON-ready dict (raises TrimError); with ``save``
    the state-space model is written there (.npz or .mat, :mod:`quadgen.analysis.statespace_io`)."""
    from quadgen.analysis.linearize import (
        all_loop_margins,
        continuous_attitude_loop,
        continuous_plant,
        linearize,
        loop_transfer,
        modes,
    )
    from quadgen.analysis.motor_lag import MIN_GM_DB, MIN_PM_DEG, max_motor_tau
    from quadgen.analysis.noise_gain import noise_gains, sensor_noise_std
    from quadgen.analysis.trim import trim_point

    min_gm_db = MIN_GM_DB if min_gm_db is None else min_gm_db
    min_pm_deg = MIN_PM_DEG if min_pm_deg is None else min_pm_deg
    trim = trim_point(at, params, gains, motor_tau=motor_tau, feedforward=feedforward)
    lin = linearize(trim, params)
    mode_list = modes(lin.A, lin.dt)
    margins = all_loop_margins(trim, params)
    att = continuous_attitude_loop(params, gains)
    plant = continuous_plant(trim, params)
    sys = lin.sys
    report: dict = {
        "at": at,
        "motor_tau_s": trim.motor_tau,
        "trim": trim.summary(),
        "gains": {n: float(gains[i]) for i, n in enumerate(layout.GAINS)},
        "dt": lin.dt,
        "spectral_radius": lin.spectral_radius,
        "stable": lin.spectral_radius < 1.0,
        "modes": [m.as_dict() for m in mode_list],
        "margins": {ch: m.as_dict() for ch, m in margins.items()},
        "continuous_attitude_poles": [[p.real, p.imag] for p in np.sort_complex(np.linalg.eigvals(att.A))],
        "continuous_plant_poles": [[p.real, p.imag] for p in np.sort_complex(np.linalg.eigvals(plant.A))],
        "state_space": {
            "description": "discrete closed loop x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k]; x: closed-loop "
                           "state, u: reference perturbation (moving frame), y: selected states",
            "dt": lin.dt, "states": list(sys.state_labels), "inputs": list(sys.input_labels),
            "outputs": list(sys.output_labels),
            "A": np.asarray(sys.A).tolist(), "B": np.asarray(sys.B).tolist(),
            "C": np.asarray(sys.C).tolist(), "D": np.asarray(sys.D).tolist(),
        },
    }
    if lin.spectral_radius < 1.0:
        ng = noise_gains(trim, params)
        att_rates = sensor_noise_std("sensor_noise")
        att_rates[: layout.STATE.index("phi")] = 0.0
        report["noise_gain"] = {
            "description": "RMS motor-command deviation (N) per unit white measurement noise, per channel "
                           "(largest over the motors); and the RMS per motor for two noise levels",
            "per_channel_N_per_unit": ng.per_channel(),
            "motor_rms_N": {"sensor_noise_attitude_and_rates": float(np.max(ng.rms(att_rates))),
                            "sih_gyro": float(np.max(ng.rms(sensor_noise_std("sih_gyro"))))},
        }
    if tau_search:
        report["motor_lag_tolerance"] = {
            "min_gm_db": min_gm_db, "min_pm_deg": min_pm_deg,
            "stability": max_motor_tau(at, params, gains, "stability", feedforward=feedforward).as_dict(),
            "margins": max_motor_tau(at, params, gains, "margins", min_gm_db=min_gm_db, min_pm_deg=min_pm_deg,
                                     feedforward=feedforward).as_dict(),
        }
    if plot_dir is not None:
        from quadgen.analysis.linear_plots import write_figures

        loops = {ch: loop_transfer(trim, params, ch) for ch in margins}
        report["figures"] = [str(p) for p in write_figures(plot_dir, lin, loops, margins, att)]
    if save is not None:
        from quadgen.analysis.statespace_io import save_state_space

        path = save_state_space(save, sys, {
            "trim": at, "motor_tau_s": float(trim.motor_tau), "gains": np.asarray(gains, dtype=float),
            "gain_names": np.array(list(layout.GAINS), dtype=object), "trim_state": trim.s, "trim_ref": trim.ref})
        report["saved"] = str(path)
    return report


def _print_linearize(rep: dict) -> None:
    t = rep["trim"]
    print(f"trim point: {rep['at']}  (speed {t['speed_m_s']:.3f} m/s, turn rate {t['turn_rate_rad_s']:.4f} rad/s, "
          f"bank {t['bank_deg']:.3f} deg, total thrust {t['T_total_N']:.4f} N, residual {t['residual']:.1e})")
    print("gains: " + ", ".join(f"{k} = {v:g}" for k, v in rep["gains"].items()))
    verdict = "stable" if rep["stable"] else "UNSTABLE"
    lag = f"motor lag tau = {rep['motor_tau_s'] * 1e3:g} ms" if rep["motor_tau_s"] > 0 else "no motor lag"
    n_states = len(rep["state_space"]["states"])
    print(f"discrete closed loop (dt = {rep['dt']:g} s, {n_states} states, {lag}): spectral radius "
          f"{rep['spectral_radius']:.6f} -> {verdict}")
    print(f"  {'|z|':>9} {'wn (rad/s)':>11} {'zeta':>8}  dominant state")
    for m in rep["modes"]:
        print(f"  {m['abs_z']:9.6f} {m['wn_rad_s']:11.4f} {m['zeta']:8.4f}  {m['state']}")
    print("loops cut at the plant input (body torques, collective thrust), negative-feedback convention:")
    print(f"  {'channel':8} {'GM up (dB)':>11} {'GM down (dB)':>13} {'PM (deg)':>9} {'w_gc (rad/s)':>13}")
    for ch, m in rep["margins"].items():
        print(f"  {ch:8} {_fmt(m['upper_gain_margin_db'], '11.2f'):>11} {_fmt(m['lower_gain_margin_db'], '13.2f'):>13} "
              f"{_fmt(m['phase_margin_deg'], '9.2f'):>9} {_fmt(m['w_gain_crossover_rad_s'], '13.3f'):>13}")
    poles = ", ".join(f"{re:.4f}{im:+.4f}j" for re, im in rep["continuous_attitude_poles"])
    print(f"continuous attitude loop poles: {poles}")
    tol = rep.get("motor_lag_tolerance")
    if tol:
        print("largest motor time constant these gains tolerate at this trim point:")
        for key, label in (("stability", "stable"),
                           ("margins", f"GM >= {tol['min_gm_db']:g} dB and PM >= {tol['min_pm_deg']:g} deg")):
            r = tol[key]
            value = (f">= {r['tau_max_s'] * 1e3:.1f} ms (searched up to {r['tau_max_s'] * 1e3:g} ms)" if r["capped"]
                     else f"{r['tau_max_s'] * 1e3:.1f} ms")
            why = f"; beyond it: {r['limited_by']}" if r.get("limited_by") else ""
            print(f"  {label}: {value}{why}")
    ng = rep.get("noise_gain")
    if ng:
        rms = ng["motor_rms_N"]
        print(f"noise gain: RMS motor command {rms['sensor_noise_attitude_and_rates']:.3f} N from the sensor_noise "
              f"scenario's attitude and rate noise, {rms['sih_gyro']:.3f} N from PX4 SIH's gyro noise "
              f"(white, per sample; hover thrust {rep['trim']['T_total_N'] / layout.N_MOTORS:.3f} N per motor)")
    for f in rep.get("figures", []):
        print(f"wrote {f}")
    if rep.get("saved"):
        print(f"wrote {rep['saved']} (A, B, C, D, dt and the names)")


def linearize_main(argv: Sequence[str] | None = None) -> int:
    """``quadgen linearize``: see the module docstring.  Returns the exit code."""
    from quadgen.analysis.linearize import gains_from_action
    from quadgen.analysis.statespace_io import SaveError, check_output_path
    from quadgen.analysis.trim import TrimError

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        try:
            args = _linearize_parser().parse_args(_merge_negative_values(argv, ("--action",)))
        except SystemExit as exc:          # --help
            return int(exc.code or 0)
        if args.save is not None:
            check_output_path(args.save)   # before any work
        if args.plot is not None:
            from quadgen.io.atomic import OutputError
            from quadgen.io.outputs import check_output_dir

            try:
                check_output_dir(args.plot)  # a file where the folder goes, unwritable, full disk
            except OutputError as exc:
                raise InputError(str(exc)) from None
        params = _load_params(args.params)
        if args.action is not None and args.gains != "manual":
            raise InputError("use either --gains FILE or --action, not both (--action scales the manual gains)")
        if args.action is not None:
            gains = gains_from_action(params, parse_action(args.action))
        elif args.gains == "manual":
            gains = params.gains.to_vector()
        else:
            gains = load_gains_file(args.gains, params)
        try:
            rep = linearize_report(params, gains, args.at, args.plot, motor_tau=args.motor_tau,
                                   feedforward=args.feedforward, tau_search=not args.no_tau_search,
                                   min_gm_db=args.min_gm, min_pm_deg=args.min_pm, save=args.save)
        except OSError as exc:
            raise InputError(f"cannot write {exc.filename or args.save or args.plot}: "
                             f"{exc.strerror or exc}") from None
    except (InputError, TrimError, SaveError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(_dump(rep))
    else:
        _print_linearize(rep)
    return 0


# --------------------------------------------------------------------------------------------------
# quadgen certify


def _certify_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="quadgen certify",
                description="Sampled stability check and Lyapunov certificate over the whole action box "
                            "[-1, 1]^5 at every trim point.")
    p.add_argument("--grid", type=int, default=5, metavar="K", help="grid points per action axis (K^5 + 32 vertices)")
    p.add_argument("--margin-grid", type=int, default=None, metavar="K",
                   help="grid for the loop margins (default: the same K)")
    p.add_argument("--motor-tau", type=_motor_tau_arg, default=0.0, metavar="S",
                   help="first-order motor time constant in the closed loop, seconds (default 0: no lag)")
    p.add_argument("--at", default=None, metavar="NAMES",
                   help="comma-separated trim points to certify (default: hover,forward,banked)")
    p.add_argument("--no-lmi", action="store_true", help="skip the Lyapunov certificate (the LMI)")
    p.add_argument("--no-tau-search", action="store_true",
                   help="skip the search for the largest motor time constant over the box")
    p.add_argument("--require-certificate", action="store_true",
                   help="exit 1 unless the Lyapunov certificate holds at every trim point")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--params", default=None, metavar="FILE", help="parameter TOML overriding the defaults")
    return p


def print_certificate(cert: dict[str, dict], seconds: float | None = None) -> None:
    """The sampled check and the certificate as a table (the figures the README quotes)."""
    first = next(iter(cert.values()))
    lag = f", motor time constant {first['motor_tau_s'] * 1e3:g} ms" if first.get("motor_tau_s") else ""
    print(f"SAMPLED CHECK (gains held fixed): gain law eq (22), a = {first['a']:g}{lag}, {first['points']} gain "
          f"vectors per trim point (32 vertices + {first['grid']}^5 grid); margins on the {first['margin_grid']}^5 "
          f"grid, loops {', '.join(first.get('margin_channels', []))}")
    print(f"  {'trim':8} {'worst rho':>10} {'min zeta':>9} {'min GM (dB)':>12} {'min PM (deg)':>13} {'max safe a':>11}"
          f" {'max tau (ms)':>13}  verdict")
    for name, c in cert.items():
        safe = c.get("max_safe_a")
        safe_s = "n/a" if safe is None else (f">={safe:.3f}" if c.get("max_safe_a_capped") else f"{safe:.4f}")
        tau = c.get("max_safe_motor_tau_s")
        tau_s = "n/a" if tau is None else (f">={tau * 1e3:.0f}" if c.get("max_safe_motor_tau_capped")
                                           else f"{tau * 1e3:.1f}")
        print(f"  {name:8} {_fmt(c['worst_spectral_radius'], '10.6f'):>10} {c['min_damping']:9.4f} "
              f"{_fmt(c['min_gain_margin_db'], '12.2f'):>12} {_fmt(c['min_phase_margin_deg'], '13.2f'):>13} "
              f"{safe_s:>11} {tau_s:>13}  {'stable' if c['stable'] else 'UNSTABLE'}")
    for name, c in cert.items():
        print(f"{name}: {c['verdict']}")
        w = c["worst_spectral_radius_at"]
        ties = f" (and {w['ties']} more gain vectors within 1e-12)" if w.get("ties") else ""
        print(f"  worst spectral radius at action {w['action']}{ties}")
        d = c["min_damping_at"]
        print(f"  smallest damping at action {d['action']} (mode w_n = {d['wn_rad_s']:.3f} rad/s"
              f"{', ' + d['mode_state'] if 'mode_state' in d else ''})")
        g = c["min_gain_margin_at"]
        print(f"  smallest gain margin: {g['channel']} loop, gain {g['direction']}, at action {g['action']}")
        pm = c["min_phase_margin_at"]
        print(f"  smallest phase margin: {pm['channel']} loop at action {pm['action']}")
        if "max_safe_a_note" in c:
            print(f"  max safe a: {c['max_safe_a_note']}")
        if "max_safe_a_limited_by" in c:
            lim = c["max_safe_a_limited_by"]
            print(f"    first unstable there: action {lim['action']} (spectral radius "
                  f"{_fmt(lim['spectral_radius'], '.7f')}, mode {lim.get('mode_state')})")
        if "max_safe_motor_tau_note" in c:
            print(f"  max motor time constant: {c['max_safe_motor_tau_note']}")
            lim = c.get("max_safe_motor_tau_limited_by") or {}
            if "action" in lim:
                print(f"    first unstable there: action {lim['action']} (spectral radius "
                      f"{_fmt(lim['spectral_radius'], '.7f')}, mode {lim.get('mode_state')})")
    if any("lyapunov" in c for c in cert.values()):
        print("CERTIFICATE (common quadratic Lyapunov function of the linearised loop, LMI over the 32 vertex "
              "matrices; covers every gain in the box, fixed or changing at every step):")
        for name, c in cert.items():
            if "lyapunov" in c:
                print(f"  {name}: {c['lyapunov']['claim']}")
    if seconds is not None:
        print(f"certify took {seconds:.1f} s")


def certify_main(argv: Sequence[str] | None = None) -> int:
    """``quadgen certify``: see the module docstring.  Returns the exit code."""
    from quadgen.analysis.certify import action_points, certify
    from quadgen.analysis.trim import TRIM_NAMES, TrimError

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
        cert = certify(params, grid=args.grid, margin_grid=args.margin_grid, motor_tau=args.motor_tau,
                       lmi=not args.no_lmi, tau_search=not args.no_tau_search, trims=trims)
        seconds = time.perf_counter() - t0
    except (InputError, TrimError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(_dump(cert))
    else:
        print_certificate(cert, seconds)
    ok = all(c["stable"] for c in cert.values())
    if args.require_certificate:
        ok &= all(c.get("lyapunov", {}).get("certified", False) for c in cert.values())
    return 0 if ok else 1
