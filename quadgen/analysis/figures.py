"""Figures of the paper's results (section 5): error norm, tracking, 3-D path, gains over time.

Drawn with matplotlib's object API on the Agg canvas (no pyplot, no global backend switch, safe in
headless runs and threads).  Every function writes its file atomically: the figure is saved to a
temporary name with the same extension in the target folder, then moved over ``path`` with
``os.replace``.  The format follows the extension (.png, .pdf, .svg, ...).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from quadgen.analysis.metrics import temp_file_beside
from quadgen.model import layout

__all__ = [
    "PAPER_CORNERS_S",
    "plot_error_norm",
    "plot_gains",
    "plot_path_3d",
    "plot_position_tracking",
    "save_figure",
]

#: Corners into and out of the circle of the section-5 task (s): the error spikes of figures 5-6.
PAPER_CORNERS_S: tuple[float, float] = (12.5, 32.5)

_GAIN_LABELS: dict[str, str] = {
    "kP1_att": r"$k_{P1,\phi\theta}$", "kP1_psi": r"$k_{P1,\psi}$", "kP2_att": r"$k_{P2,\phi\theta}$",
    "kP2_psi": r"$k_{P2,\psi}$", "kD_att": r"$k_{D,\phi\theta}$",
}


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), constrained_layout=True)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 150) -> Path:
    """Save ``fig`` to ``path`` atomically (temporary file with the same extension, then replace)."""
    path = Path(path)
    ext = path.suffix.lower().lstrip(".")
    if not ext:
        raise ValueError(f"figure path needs an extension (.png, .pdf, .svg, ...): {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = temp_file_beside(path)
    os.close(fd)
    try:
        fig.savefig(tmp, format=ext, dpi=dpi)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def _check_t(t: Any) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t must be a non-empty 1-D array, got shape {t.shape}")
    return t


def _xyz(name: str, a: Any, n: int | None = None) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] < 3:
        raise ValueError(f"{name} must have shape (T, 3) (or (T, 4) with yaw), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} has {a.shape[0]} samples, t has {n}")
    return a[:, :3]


def plot_error_norm(t: Any, series: Mapping[str, Any], path: str | Path,
                    corners: Sequence[float] | None = PAPER_CORNERS_S,
                    title: str = "Attitude error norm", dpi: int = 150) -> Path:
    """||e_eta|| over time on a log axis, one line per label (the paper's figures 5 and 6).

    ``corners`` (s) are marked with light vertical lines (default: 12.5 s and 32.5 s); ``None``
    marks none.  Values <= 0 (e.g. exactly zero on the ground) are left out of the log plot.
    """
    t = _check_t(t)
    if not series:
        raise ValueError("no series to plot")
    fig = _new_figure(8.0, 3.6)
    ax = fig.add_subplot()
    for label, err in series.items():
        e = np.asarray(err, dtype=float)
        if e.shape != t.shape:
            raise ValueError(f"series {label!r} has shape {e.shape}, t has {t.shape}")
        ax.plot(t, np.where(e > 0, e, np.nan), label=str(label), linewidth=1.0)
    for c in corners or ():
        ax.axvline(float(c), color="0.6", linewidth=0.8, linestyle=":", zorder=0)
    positive = [np.asarray(e, dtype=float) for e in series.values()]
    if any(np.any(e > 0) for e in positive):
        ax.set_yscale("log")
    else:  # an attitude error that is exactly zero throughout (a purely vertical flight)
        ax.set_ylim(-1.0, 1.0)
    ax.set_xlim(float(t[0]), float(t[-1]))
    ax.set_xlabel("time (s)")
    ax.set_ylabel(r"$\|e_\eta\|$ (rad)")
    ax.set_title(title)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return save_figure(fig, path, dpi)


def plot_position_tracking(t: Any, pos: Any, ref: Any, path: str | Path,
                           title: str = "Position tracking", dpi: int = 150) -> Path:
    """x, y and altitude (-z) against their references, three stacked axes sharing time.

    ``pos`` and ``ref`` are (T, 3) NED positions (a (T, 4) reference with yaw is accepted).
    """
    t = _check_t(t)
    p = _xyz("pos", pos, t.size)
    r = _xyz("ref", ref, t.size)
    fig = _new_figure(8.0, 6.0)
    axes = fig.subplots(3, 1, sharex=True)
    labels = ("x, north (m)", "y, east (m)", "altitude -z (m)")
    signs = (1.0, 1.0, -1.0)
    for i, ax in enumerate(axes):
        ax.plot(t, signs[i] * r[:, i], color="0.5", linestyle="--", linewidth=1.0, label="reference")
        ax.plot(t, signs[i] * p[:, i], linewidth=1.0, label="vehicle")
        ax.set_ylabel(labels[i])
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    return save_figure(fig, path, dpi)


def plot_path_3d(pos: Any, ref: Any, path: str | Path, title: str = "Flight path", dpi: int = 150) -> Path:
    """3-D path (north, east, altitude = -z) of the vehicle and the reference."""
    p = _xyz("pos", pos)
    r = _xyz("ref", ref)
    fig = _new_figure(6.5, 5.5)
    ax = fig.add_subplot(projection="3d")
    ax.plot(r[:, 0], r[:, 1], -r[:, 2], color="0.5", linestyle="--", linewidth=1.0, label="reference")
    ax.plot(p[:, 0], p[:, 1], -p[:, 2], linewidth=1.0, label="vehicle")
    ax.set_xlabel("north (m)")
    ax.set_ylabel("east (m)")
    ax.set_zlabel("altitude (m)")
    # Equal scale north/east; altitude stretched to at least half the horizontal extent.
    both = np.concatenate([p, r])
    span = np.maximum(np.ptp(both, axis=0), 1e-3)
    horiz = max(span[0], span[1])
    ax.set_box_aspect((span[0], span[1], max(span[2], horiz / 2.0)))
    ax.set_title(title)
    ax.legend(loc="best", fontsize="small")
    return save_figure(fig, path, dpi)


def plot_gains(t: Any, gains: Any, names: Sequence[str] | None, path: str | Path,
               title: str = "Inner-loop gains", dpi: int = 150) -> Path:
    """The tuned gains over time, one stacked axis each (the paper's figure 7).

    ``gains`` is (T, k) with column names ``names``; ``None`` means the five tuned gains in
    layout.TUNED_GAINS order.
    """
    t = _check_t(t)
    g = np.asarray(gains, dtype=float)
    if g.ndim != 2 or g.shape[0] != t.size:
        raise ValueError(f"gains must have shape ({t.size}, k), got {g.shape}")
    names = list(layout.TUNED_GAINS if names is None else names)
    if len(names) != g.shape[1]:
        raise ValueError(f"{len(names)} names for {g.shape[1]} gain columns")
    fig = _new_figure(8.0, 1.5 + 1.4 * len(names))
    axes = np.atleast_1d(fig.subplots(len(names), 1, sharex=True))
    for i, (ax, name) in enumerate(zip(axes, names, strict=True)):
        ax.plot(t, g[:, i], linewidth=1.0)
        ax.set_ylabel(_GAIN_LABELS.get(name, name))
        ax.grid(True, alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    return save_figure(fig, path, dpi)
