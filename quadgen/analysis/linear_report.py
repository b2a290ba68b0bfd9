"""What ``quadgen linearize`` reports at a trim point: the discrete closed loop's modes, the loop
margins, the continuous attitude loop, the largest motor time constant the gains tolerate, the noise
gain and the state-space model (docs/linear.md), as a JSON-ready dict and as text.
"""

from __future__ import annotations

import math

import numpy as np

from quadgen.analysis.linear_plots import write_figures
from quadgen.analysis.linearize import continuous_attitude_loop, continuous_plant, linearize, modes
from quadgen.analysis.margins import all_loop_margins, loop_transfer
from quadgen.analysis.motor_lag import MIN_GM_DB, MIN_PM_DEG, max_motor_tau
from quadgen.analysis.noise_gain import noise_gains, sensor_noise_std
from quadgen.analysis.statespace_io import save_state_space
from quadgen.analysis.trim import trim_point
from quadgen.model import layout
from quadgen.model.params import Params

__all__ = ["fmt", "linearize_report", "linearize_text"]


def fmt(v: float | None, spec: str = ".4f") -> str:
    """A number for a table; "n/a" when there is none or it is not finite."""
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


def linearize_report(params: Params, gains: np.ndarray, at: str, plot_dir: str | None = None,
                     motor_tau_s: float = 0.0, feedforward: bool = False, tau_search: bool = True,
                     min_gm_db: float | None = None, min_pm_deg: float | None = None,
                     save: str | None = None) -> dict:
    """Everything ``quadgen linearize`` reports, as a JSON-ready dict (raises TrimError); with ``save``
    the state-space model is written there (.npz or .mat, :mod:`quadgen.analysis.statespace_io`)."""
    min_gm_db = MIN_GM_DB if min_gm_db is None else min_gm_db
    min_pm_deg = MIN_PM_DEG if min_pm_deg is None else min_pm_deg
    trim = trim_point(at, params, gains, motor_tau_s=motor_tau_s, feedforward=feedforward)
    lin = linearize(trim, params)
    mode_list = modes(lin.A, lin.dt)
    margins = all_loop_margins(trim, params)
    att = continuous_attitude_loop(params, gains)
    plant = continuous_plant(trim, params)
    sys = lin.sys
    report: dict = {
        "at": at,
        "motor_tau_s": trim.motor_tau_s,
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
        loops = {ch: loop_transfer(trim, params, ch) for ch in margins}
        report["figures"] = [str(p) for p in write_figures(plot_dir, lin, loops, margins, att)]
    if save is not None:
        path = save_state_space(save, sys, {
            "trim": at, "motor_tau_s": float(trim.motor_tau_s), "gains": np.asarray(gains, dtype=float),
            "gain_names": np.array(list(layout.GAINS), dtype=object), "trim_state": trim.s, "trim_ref": trim.ref})
        report["saved"] = str(path)
    return report


def linearize_text(rep: dict) -> str:
    """The report of :func:`linearize_report` as the text ``quadgen linearize`` prints."""
    lines: list[str] = []
    add = lines.append
    t = rep["trim"]
    add(f"trim point: {rep['at']}  (speed {t['speed_m_s']:.3f} m/s, turn rate {t['turn_rate_rad_s']:.4f} rad/s, "
        f"bank {t['bank_deg']:.3f} deg, total thrust {t['T_total_N']:.4f} N, residual {t['residual']:.1e})")
    add("gains: " + ", ".join(f"{k} = {v:g}" for k, v in rep["gains"].items()))
    verdict = "stable" if rep["stable"] else "UNSTABLE"
    lag = f"motor lag tau = {rep['motor_tau_s'] * 1e3:g} ms" if rep["motor_tau_s"] > 0 else "no motor lag"
    n_states = len(rep["state_space"]["states"])
    add(f"discrete closed loop (dt = {rep['dt']:g} s, {n_states} states, {lag}): spectral radius "
        f"{rep['spectral_radius']:.6f} -> {verdict}")
    add(f"  {'|z|':>9} {'wn (rad/s)':>11} {'zeta':>8}  dominant state")
    for m in rep["modes"]:
        add(f"  {m['abs_z']:9.6f} {m['wn_rad_s']:11.4f} {m['zeta']:8.4f}  {m['state']}")
    add("loops cut at the plant input (body torques, collective thrust), negative-feedback convention:")
    add(f"  {'channel':8} {'GM up (dB)':>11} {'GM down (dB)':>13} {'PM (deg)':>9} {'w_gc (rad/s)':>13}")
    for ch, m in rep["margins"].items():
        add(f"  {ch:8} {fmt(m['upper_gain_margin_db'], '11.2f'):>11} {fmt(m['lower_gain_margin_db'], '13.2f'):>13} "
            f"{fmt(m['phase_margin_deg'], '9.2f'):>9} {fmt(m['w_gain_crossover_rad_s'], '13.3f'):>13}")
    poles = ", ".join(f"{re:.4f}{im:+.4f}j" for re, im in rep["continuous_attitude_poles"])
    add(f"continuous attitude loop poles: {poles}")
    tol = rep.get("motor_lag_tolerance")
    if tol:
        add("largest motor time constant these gains tolerate at this trim point:")
        for key, label in (("stability", "stable"),
                           ("margins", f"GM >= {tol['min_gm_db']:g} dB and PM >= {tol['min_pm_deg']:g} deg")):
            r = tol[key]
            value = (f">= {r['tau_max_s'] * 1e3:.1f} ms (searched up to {r['tau_max_s'] * 1e3:g} ms)" if r["capped"]
                     else f"{r['tau_max_s'] * 1e3:.1f} ms")
            why = f"; beyond it: {r['limited_by']}" if r.get("limited_by") else ""
            add(f"  {label}: {value}{why}")
    ng = rep.get("noise_gain")
    if ng:
        rms = ng["motor_rms_N"]
        add(f"noise gain: RMS motor command {rms['sensor_noise_attitude_and_rates']:.3f} N from the sensor_noise "
            f"scenario's attitude and rate noise, {rms['sih_gyro']:.3f} N from PX4 SIH's gyro noise "
            f"(white, per sample; hover thrust {rep['trim']['T_total_N'] / layout.N_MOTORS:.3f} N per motor)")
    for f in rep.get("figures", []):
        add(f"wrote {f}")
    if rep.get("saved"):
        add(f"wrote {rep['saved']} (A, B, C, D, dt and the names)")
    return "\n".join(lines)
