"""Figures of the paper's results (section 5): error norm, tracking, 3-D path, gains over time.

Drawn with matplotlib's object API on the Agg canvas (no pyplot, no global backend switch, safe in
headless runs and threads).  Every function writes its file atomically through
:mod:`quadgen.io.atomic` (a temporary file in the target folder, then ``os.replace``).  The format
follows the extension (.png, .pdf, .svg, ...).

Conventions: a title says what was flown (the caller passes scenario, seeds, checkpoint, gains file);
axes never use an offset (a flat gain of 2.000001 is drawn as 2.000001, not "+2" and a swing);
legend entries carry their units; lines that coincide are drawn dashed and named as such.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from quadgen.io.atomic import write_with
from quadgen.model import layout

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "PAPER_CORNERS_S",
    "error_norm_figure",
    "gains_figure",
    "plot_error_norm",
    "plot_gains",
    "plot_path_3d",
    "plot_position_tracking",
    "position_figure",
    "save_figure",
    "title_lines",
]

#: Corners into and out of the circle of the section-5 task (s): the error spikes of figures 5-6.
PAPER_CORNERS_S: tuple[float, float] = (12.5, 32.5)

_GAIN_LABELS: dict[str, str] = {
    "kP1_att": r"$k_{P1,\phi\theta}$", "kP1_psi": r"$k_{P1,\psi}$", "kP2_att": r"$k_{P2,\phi\theta}$",
    "kP2_psi": r"$k_{P2,\psi}$", "kD_att": r"$k_{D,\phi\theta}$",
}


def _new_figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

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
    return write_with(path, lambda f: fig.savefig(f, format=ext, dpi=dpi))


def title_lines(title: str, **facts: Any) -> str:
    """``title`` and, on a second line, ``key: value`` for every fact that is given (not None)."""
    parts = [f"{k.replace('_', ' ')} {v}" for k, v in facts.items() if v is not None and v != ""]
    return title + ("\n" + ", ".join(parts) if parts else "")


def _no_offset(ax: Axes) -> None:
    """Plain tick labels: no offset or scientific factor that makes a flat line look like it swings."""
    ax.ticklabel_format(axis="y", useOffset=False, style="plain")


def _coincide(series: Mapping[str, np.ndarray]) -> dict[str, str]:
    """``{label: earlier label}`` for every series equal (to 1e-9 relative) to one drawn before it."""
    out: dict[str, str] = {}
    seen: list[tuple[str, np.ndarray]] = []
    for label, e in series.items():
        for other, f in seen:
            if e.shape == f.shape and np.allclose(e, f, rtol=1e-9, atol=0.0, equal_nan=True):
                out[label] = other
                break
        seen.append((label, e))
    return out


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
    """:func:`error_norm_figure` saved to ``path``."""
    return save_figure(error_norm_figure(t, series, corners, title), path, dpi)


def error_norm_figure(t: Any, series: Mapping[str, Any], corners: Sequence[float] | None = PAPER_CORNERS_S,
                      title: str = "Attitude error norm") -> Figure:
    """||e_eta|| over time on a log axis, one line per label (the paper's figures 5 and 6).

    Each legend entry gives the line's RMSE in rad; a series equal to one before it is drawn dashed
    and its entry says which one it coincides with.  ``corners`` (s) are marked with light vertical
    lines (default: 12.5 s and 32.5 s); ``None`` marks none.  Values <= 0 (e.g. exactly zero on the
    ground) are left out of the log plot.
    """
    t = _check_t(t)
    if not series:
        raise ValueError("no series to plot")
    arrays = {str(label): np.asarray(err, dtype=float) for label, err in series.items()}
    for label, e in arrays.items():
        if e.shape != t.shape:
            raise ValueError(f"series {label!r} has shape {e.shape}, t has {t.shape}")
    same = _coincide(arrays)
    fig = _new_figure(8.0, 3.8)
    ax = fig.add_subplot()
    for label, e in arrays.items():
        rmse = float(np.sqrt(np.mean(e * e)))
        text = f"{label}: RMSE {rmse:.4g} rad"
        style = "-"
        if label in same:
            text += f" (coincides with {same[label]})"
            style = "--"
        ax.plot(t, np.where(e > 0, e, np.nan), label=text, linewidth=1.0, linestyle=style)
    for c in corners or ():
        ax.axvline(float(c), color="0.6", linewidth=0.8, linestyle=":", zorder=0)
    if any(np.any(e > 0) for e in arrays.values()):
        ax.set_yscale("log")
    else:  # an attitude error that is exactly zero throughout (a purely vertical flight)
        ax.set_ylim(-1.0, 1.0)
    ax.set_xlim(float(t[0]), float(t[-1]))
    ax.set_xlabel("time (s)")
    ax.set_ylabel(r"$\|e_\eta\|$ (rad)")
    ax.set_title(title, fontsize="medium")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_position_tracking(t: Any, pos: Any, ref: Any, path: str | Path,
                           title: str = "Position tracking", dpi: int = 150) -> Path:
    """:func:`position_figure` saved to ``path``."""
    return save_figure(position_figure(t, pos, ref, title), path, dpi)


def position_figure(t: Any, pos: Any, ref: Any, title: str = "Position tracking") -> Figure:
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
        ax.plot(t, signs[i] * r[:, i], color="0.5", linestyle="--", linewidth=1.0, label="reference (m)")
        ax.plot(t, signs[i] * p[:, i], linewidth=1.0, label="vehicle (m)")
        ax.set_ylabel(labels[i])
        ax.grid(True, alpha=0.3)
        _no_offset(ax)
    axes[0].legend(loc="best", fontsize="small")
    axes[0].set_title(title, fontsize="medium")
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    return fig


def plot_path_3d(pos: Any, ref: Any, path: str | Path, title: str = "Flight path", dpi: int = 150) -> Path:
    """3-D path (north, east, altitude = -z) of the vehicle and the reference."""
    p = _xyz("pos", pos)
    r = _xyz("ref", ref)
    fig = _new_figure(6.5, 5.5)
    ax = fig.add_subplot(projection="3d")
    ax.plot(r[:, 0], r[:, 1], -r[:, 2], color="0.5", linestyle="--", linewidth=1.0, label="reference (m)")
    ax.plot(p[:, 0], p[:, 1], -p[:, 2], linewidth=1.0, label="vehicle (m)")
    ax.set_xlabel("north (m)")
    ax.set_ylabel("east (m)")
    ax.set_zlabel("altitude (m)")
    # Equal scale north/east; altitude stretched to at least half the horizontal extent.
    both = np.concatenate([p, r])
    span = np.maximum(np.ptp(both, axis=0), 1e-3)
    horiz = max(span[0], span[1])
    ax.set_box_aspect((span[0], span[1], max(span[2], horiz / 2.0)))
    ax.set_title(title, fontsize="medium")
    ax.legend(loc="best", fontsize="small")
    return save_figure(fig, path, dpi)


def plot_gains(t: Any, gains: Any, names: Sequence[str] | None, path: str | Path,
               title: str = "Inner-loop gains", dpi: int = 150, reference: Sequence[float] | None = None,
               label: str = "tuned", reference_label: str = "manual") -> Path:
    """:func:`gains_figure` saved to ``path``."""
    return save_figure(gains_figure(t, gains, names, title, reference, label, reference_label), path, dpi)


def gains_figure(t: Any, gains: Any, names: Sequence[str] | None = None, title: str = "Inner-loop gains",
                 reference: Sequence[float] | None = None, label: str = "tuned",
                 reference_label: str = "manual") -> Figure:
    """The tuned gains over time, one stacked axis each (the paper's figure 7).

    ``gains`` is (T, k) with column names ``names``; ``None`` means the five tuned gains in
    layout.TUNED_GAINS order.  ``reference`` (k values, e.g. the manual gains) is drawn as a dashed
    line on each axis.  Axes have no offset, and a gain that stays (nearly) constant gets a y range of
    at least 1 % of its value, so rounding noise cannot look like a swing.
    """
    t = _check_t(t)
    g = np.asarray(gains, dtype=float)
    if g.ndim != 2 or g.shape[0] != t.size:
        raise ValueError(f"gains must have shape ({t.size}, k), got {g.shape}")
    names = list(layout.TUNED_GAINS if names is None else names)
    if len(names) != g.shape[1]:
        raise ValueError(f"{len(names)} names for {g.shape[1]} gain columns")
    ref = None if reference is None else np.asarray(reference, dtype=float).reshape(-1)
    if ref is not None and ref.size != g.shape[1]:
        raise ValueError(f"{ref.size} reference values for {g.shape[1]} gain columns")
    fig = _new_figure(8.0, 1.7 + 1.4 * len(names))
    axes = np.atleast_1d(fig.subplots(len(names), 1, sharex=True))
    for i, (ax, name) in enumerate(zip(axes, names, strict=True)):
        col = g[:, i]
        ax.plot(t, col, linewidth=1.0, label=label)
        if ref is not None:
            ax.axhline(float(ref[i]), color="0.5", linestyle="--", linewidth=0.9,
                       label=f"{reference_label} ({ref[i]:.4g})")
        lo, hi = float(np.nanmin(col)), float(np.nanmax(col))
        if ref is not None:
            lo, hi = min(lo, float(ref[i])), max(hi, float(ref[i]))
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        floor = 0.005 * max(abs(mid), 1e-9)
        if np.isfinite(mid) and half < floor:
            ax.set_ylim(mid - floor * 1.1, mid + floor * 1.1)
        _no_offset(ax)
        ax.set_ylabel(_GAIN_LABELS.get(name, name))
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="x-small")
    axes[0].set_title(title, fontsize="medium")
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    return fig
