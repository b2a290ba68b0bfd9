"""Figures of the linear analysis: Bode plots of the loops cut at the plant input, step responses of the
closed loop, and the pole map.  Matplotlib's Agg canvas (no pyplot, no display); every file is written
atomically (a temporary file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from quadgen.analysis.linearize import CHANNELS, Linearization
from quadgen.analysis.margins import Margins, batch_frequency_response, frequency_grid

if TYPE_CHECKING:
    import control
    from matplotlib.figure import Figure

_COLOURS = {"roll": "tab:blue", "pitch": "tab:orange", "yaw": "tab:green", "thrust": "tab:red"}


def _db(v: float) -> str:
    return f"{v:.1f} dB" if math.isfinite(v) else "none"


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically (temporary file + os.replace)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    FigureCanvasAgg(fig)
    try:
        fig.savefig(tmp, format="png", dpi=dpi)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def bode_figure(loops: dict[str, control.StateSpace], margins: dict[str, Margins], title: str) -> Figure:
    """Magnitude and phase of L_j(e^{j w dt}) for the roll, pitch, yaw and collective-thrust loops,
    margins marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 6.5))
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    for ch in CHANNELS:
        if ch not in loops:
            continue
        loop = loops[ch]
        w = frequency_grid(loop.dt, 1500, nyquist=True)
        resp = batch_frequency_response(loop.A[None], loop.B[:, 0][None], -loop.C[0][None],
                                        np.exp(1j * w * loop.dt))[0]
        mag_db = 20 * np.log10(np.abs(resp))
        phase = np.degrees(np.unwrap(np.angle(resp)))
        # put the phase near -180 at the gain crossover for readability
        phase -= 360.0 * np.round((phase[np.argmin(np.abs(mag_db))] + 90.0) / 360.0)
        m = margins.get(ch)
        label = ch if m is None else (f"{ch}: GM up {_db(m.upper_gain_margin_db)}, down {_db(m.lower_gain_margin_db)}, "
                                      f"PM {m.phase_margin_deg:.1f} deg")
        ax_m.semilogx(w, mag_db, color=_COLOURS[ch], label=label)
        ax_p.semilogx(w, phase, color=_COLOURS[ch])
        if m is not None and math.isfinite(m.w_gain_crossover_rad_s):
            ax_m.axvline(m.w_gain_crossover_rad_s, color=_COLOURS[ch], ls=":", lw=0.8)
            ax_p.axvline(m.w_gain_crossover_rad_s, color=_COLOURS[ch], ls=":", lw=0.8)
    ax_m.axhline(0.0, color="k", lw=0.8)
    ax_p.axhline(-180.0, color="k", lw=0.8, ls="--")
    nyq = math.pi / next(iter(loops.values())).dt
    for ax in (ax_m, ax_p):
        ax.axvline(nyq, color="grey", lw=0.8)
        ax.grid(True, which="both", alpha=0.3)
    ax_m.set_ylabel("|L| (dB)")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (rad/s); grey: Nyquist")
    ax_m.legend(fontsize=8, loc="upper right")
    ax_m.set_title(title)
    fig.tight_layout()
    return fig


def step_figure(lin: Linearization, seconds: float = 8.0) -> Figure:
    """Unit-step responses of the discrete closed loop: x_r -> x, y_r -> y, z_r -> z, psi_r -> psi,
    with the attitude each position step asks for."""
    import control
    from matplotlib.figure import Figure

    sys = lin.sys
    n = int(round(seconds / lin.dt))
    t = np.arange(n + 1) * lin.dt
    fig = Figure(figsize=(9.0, 6.5))
    axes = fig.subplots(2, 2).ravel()
    names = list(sys.output_labels)
    for ax, (inp, out) in zip(axes, (("x_r", "x"), ("y_r", "y"), ("z_r", "z"), ("psi_r", "psi")), strict=True):
        resp = control.forced_response(sys[:, list(sys.input_labels).index(inp)], T=t, U=np.ones_like(t))
        y = np.atleast_2d(resp.outputs)
        ax.plot(t, y[names.index(out)], label=f"{out} (m or rad)")
        for extra in ("phi", "theta"):
            if out != "psi" and extra in names:
                ax.plot(t, y[names.index(extra)], lw=0.9, label=f"{extra} (rad)")
        ax.axhline(1.0, color="k", lw=0.6, ls=":")
        ax.set_title(f"unit step on {inp}")
        ax.set_xlabel("t (s)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    lag = f", motor tau {lin.trim.motor_tau_s * 1e3:g} ms" if lin.trim.motor_tau_s > 0 else ""
    fig.suptitle(f"closed loop at {lin.trim.name} (discrete, dt = {lin.dt:g} s, moving frame{lag})")
    fig.tight_layout()
    return fig


def attitude_step_figure(attitude: control.StateSpace, seconds: float = 3.0) -> Figure:
    """Unit-step responses of the continuous attitude loop (phi_r -> phi, psi_r -> psi)."""
    import control
    from matplotlib.figure import Figure

    t = np.linspace(0.0, seconds, 600)
    fig = Figure(figsize=(7.0, 4.0))
    ax = fig.subplots()
    for j, (inp, out) in enumerate((("phi_r", "phi"), ("psi_r", "psi"))):
        col = 0 if j == 0 else 2
        resp = control.forced_response(attitude[col, col], T=t, U=np.ones_like(t))
        ax.plot(t, np.ravel(resp.outputs), label=f"{inp} -> {out}")
    ax.axhline(1.0, color="k", lw=0.6, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("rad")
    ax.set_title("continuous attitude loop (feedback linearisation + PD with filtered derivative)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def pole_figure(lin: Linearization) -> Figure:
    """Closed-loop poles in the z-plane with the unit circle, and a zoom near z = 1."""
    from matplotlib.figure import Figure

    z = np.linalg.eigvals(lin.A)
    fig = Figure(figsize=(9.0, 4.5))
    ax1, ax2 = fig.subplots(1, 2)
    th = np.linspace(0, 2 * np.pi, 400)
    for ax in (ax1, ax2):
        ax.plot(np.cos(th), np.sin(th), "k", lw=0.7)
        ax.plot(z.real, z.imag, "x", color="tab:red")
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("Re z")
    ax1.set_ylabel("Im z")
    lag = f", tau {lin.trim.motor_tau_s * 1e3:g} ms" if lin.trim.motor_tau_s > 0 else ""
    ax1.set_title(f"poles at {lin.trim.name}{lag}, spectral radius {np.max(np.abs(z)):.6f}")
    ax2.set_xlim(0.95, 1.005)
    ax2.set_ylim(-0.03, 0.03)
    ax2.set_title("near z = 1")
    fig.tight_layout()
    return fig


def write_figures(directory: str | Path, lin: Linearization, loops: dict[str, control.StateSpace],
                  margins: dict[str, Margins], attitude: control.StateSpace | None = None) -> list[Path]:
    """All figures of one linearisation into ``directory``; returns the paths written."""
    d = Path(directory)
    name = lin.trim.name
    lag = f", motor tau {lin.trim.motor_tau_s * 1e3:g} ms" if lin.trim.motor_tau_s > 0 else ""
    out = [
        save_figure(bode_figure(loops, margins, f"loops cut at the plant input (torques, thrust), {name}{lag}"),
                    d / f"bode_{name}.png"),
        save_figure(step_figure(lin), d / f"step_{name}.png"),
        save_figure(pole_figure(lin), d / f"poles_{name}.png"),
    ]
    if attitude is not None:
        out.append(save_figure(attitude_step_figure(attitude), d / "step_attitude_continuous.png"))
    return out
