"""The PX4 comparison as a figure: each cell's position RMSE as a ratio to stock PX4's in the same
mission and vehicle (below 1: better than stock), one bar per quadgen controller."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from quadgen.io.atomic import write_with

#: Ratios above this are drawn clipped, with their value written on the bar.
Y_MAX = 2.0


def _label(cell: dict[str, Any]) -> str:
    if cell.get("variant"):
        return f"{cell['mission']}\n{cell['variant']}"
    items = sorted(cell["vehicle"].items(), key=lambda kv: (kv[0] != "SIH_T_TAU", kv[0]))
    return "\n".join([cell["mission"], *(f"{k.removeprefix('SIH_')} {v:g}" if isinstance(v, (int, float))
                                          else f"{k} {v}" for k, v in items)])


def ratio_figure(cells: list[dict[str, Any]], path: Path | str, key: str = "position_rmse_m") -> Path:
    """Bar chart of ``key`` / stock's per (mission, vehicle) cell, written atomically to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def where(c: dict[str, Any]) -> tuple[str, tuple[tuple[str, float], ...]]:
        return c["mission"], tuple(sorted(c["vehicle"].items()))

    stock = {where(c): c.get(key) for c in cells if c["controller"] == "stock"}
    variants = {where(c): c.get("variant") for c in cells}
    groups = sorted({where(c) for c in cells if c["controller"] != "stock" and stock.get(where(c))})
    ctrls = sorted({c["controller"] for c in cells if c["controller"] != "stock"})
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(groups) + 2), 5.0))
    width = 0.8 / max(1, len(ctrls))
    for j, name in enumerate(ctrls):
        xs, ys = [], []
        for i, g in enumerate(groups):
            c = next((c for c in cells if c["controller"] == name and where(c) == g), None)
            if c is not None and c.get(key) is not None:
                xs.append(i + (j - (len(ctrls) - 1) / 2) * width)
                ys.append(c[key] / stock[g])
        ax.bar(xs, [min(y, Y_MAX) for y in ys], width=width, label=name)
        for x, y in zip(xs, ys, strict=True):
            if y > Y_MAX:
                ax.text(x, Y_MAX * 0.97, f"{y:.1f}", ha="center", va="top", fontsize=6, rotation=90)
    ax.axhline(1.0, color="k", lw=1, ls="--", label="stock PX4")
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels([_label({"mission": g[0], "vehicle": dict(g[1]), "variant": variants.get(g)}) for g in groups],
                       fontsize=7, rotation=90)
    ax.set_ylim(0.0, Y_MAX)
    ax.set_ylabel(f"{key.replace('_', ' ')} / stock")
    ax.set_title("PX4 SITL + SIH: quadgen vs stock PX4 (median of runs)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    ext = Path(path).suffix.lstrip(".") or "png"
    write_with(path, lambda f: fig.savefig(f, format=ext, dpi=120))
    plt.close(fig)
    return Path(path)
