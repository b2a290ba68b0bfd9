"""Figures of `quadgen replay`: the logged flight and its simulation on common axes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from quadgen.sim.scoring.figures import save_figure

__all__ = ["plot_position_overlay"]


def plot_position_overlay(t: Any, ref: Any, logged: Any, simulated: Any, path: str | Path,
                          title: str = "Position: log and simulation", dpi: int = 150) -> Path:
    """x, y and altitude (-z) of the reference, the logged and the simulated vehicle, (T, 3) each."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = np.asarray(t, dtype=float)
    series = {"reference (m)": np.asarray(ref, float)[:, :3], "log (m)": np.asarray(logged, float)[:, :3],
              "simulation (m)": np.asarray(simulated, float)[:, :3]}
    for name, a in series.items():
        if a.shape != (t.size, 3):
            raise ValueError(f"{name} has shape {a.shape}, expected ({t.size}, 3)")
    fig = Figure(figsize=(8.0, 6.0), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    styles = {"reference (m)": dict(color="0.5", linestyle="--"), "log (m)": dict(color="C0"),
              "simulation (m)": dict(color="C1")}
    for i, (ax, label, sign) in enumerate(zip(axes, ("x, north (m)", "y, east (m)", "altitude -z (m)"),
                                               (1.0, 1.0, -1.0), strict=True)):
        for name, a in series.items():
            ax.plot(t, sign * a[:, i], linewidth=1.0, label=name, **styles[name])
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[0].set_title(title, fontsize="medium")
    axes[-1].set_xlabel("time from the flight segment's start (s)")
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    return save_figure(fig, path, dpi)
