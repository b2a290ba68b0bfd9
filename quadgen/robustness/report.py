"""The robustness matrix's report: one record per cell (paired changes, standard errors, wins), a
summary, the JSON and the heat map.

A cell's ``agent_vs_manual_pct`` is the mean over its seeds of the per-seed change of the RMSE of
||e_eta|| (``100 (agent / manual - 1)``, the same disturbance realisation seed by seed), its
``_sem_pct`` the standard error of that mean, ``agent_wins_vs_manual`` the seeds where the agent's
RMSE is lower (:func:`quadgen.rl.evaluate.paired_change`).  A flight that diverged has no RMSE (NaN,
:mod:`quadgen.sim.engine.divergence`): its cell's means and changes are null and ``diverged`` counts such
flights per gain setting.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.rl.evaluate import paired_change
from quadgen.robustness.runner import GroupResult
from quadgen.sim.scoring.figures import save_figure

__all__ = ["CELL_KEYS", "UNITS", "cell_records", "heatmap", "report", "summary"]

CELL_KEYS: tuple[str, ...] = (
    "condition", "trajectory", "mismatch", "seeds", "manual_rmse", "static_rmse", "agent_rmse",
    "agent_vs_manual_pct", "agent_vs_manual_sem_pct", "agent_vs_static_pct", "agent_vs_static_sem_pct",
    "agent_wins_vs_manual", "diverged",
)
UNITS = {"manual_rmse": "rad", "static_rmse": "rad", "agent_rmse": "rad", "agent_vs_manual_pct": "%",
         "agent_vs_manual_sem_pct": "%", "agent_vs_static_pct": "%", "agent_vs_static_sem_pct": "%",
         "agent_wins_vs_manual": "seeds", "seeds": "seeds per cell", "wall_s": "s",
         "worse_than_manual": "cells", "mean_agent_vs_manual_pct": "%", "mean_agent_vs_static_pct": "%",
         "diverged": "flights", "diverged_cells": "cells"}


def cell_records(groups: Sequence[GroupResult], mismatch_names: Sequence[str],
                 condition_names: Mapping[str, str] | None = None) -> list[dict[str, Any]]:
    """One record per cell (keys :data:`CELL_KEYS`), condition-major, then trajectory, then mismatch."""
    cells = []
    for g in groups:
        for j, mismatch in enumerate(mismatch_names):
            manual, static, agent = (g.rmse[k][j] for k in ("manual", "static", "agent"))
            vm = paired_change(agent, manual, "x")
            vs = paired_change(agent, static, "x")
            cells.append({
                "condition": (condition_names or {}).get(g.condition, g.condition), "trajectory": g.trajectory,
                "mismatch": mismatch, "seeds": int(agent.size), "manual_rmse": float(np.mean(manual)),
                "static_rmse": float(np.mean(static)), "agent_rmse": float(np.mean(agent)),
                "agent_vs_manual_pct": vm["x_mean_pct"], "agent_vs_manual_sem_pct": vm["x_sem_pct"],
                "agent_vs_static_pct": vs["x_mean_pct"], "agent_vs_static_sem_pct": vs["x_sem_pct"],
                "agent_wins_vs_manual": vm["x_wins"],
                "diverged": {k: int(np.count_nonzero(np.isnan(g.rmse[k][j]))) for k in ("manual", "static", "agent")},
            })
    return cells


def _worse(cell: Mapping[str, Any], against: str) -> bool:
    """More than 1 % worse on the mean, or worse by more than two standard errors."""
    pct, sem = cell[f"agent_vs_{against}_pct"], cell[f"agent_vs_{against}_sem_pct"]
    if pct is None or not np.isfinite(pct):
        return True
    return bool(pct > 1.0 or (sem is not None and np.isfinite(sem) and pct > 2.0 * sem))


def _nanmean(values: np.ndarray) -> float:
    """The mean of the finite values, NaN where none is (every cell's flights diverged), without a warning."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def summary(cells: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Over all cells: mean paired changes, the worst cell, cells worse than manual and than static
    (mean change above +1 % or more than two standard errors above 0)."""
    vm = np.array([c["agent_vs_manual_pct"] for c in cells], dtype=float)
    vs = np.array([c["agent_vs_static_pct"] for c in cells], dtype=float)
    worst = int(np.nanargmax(vm)) if np.isfinite(vm).any() else 0
    best = int(np.nanargmin(vm)) if np.isfinite(vm).any() else 0
    return {
        "cells": len(cells), "mean_agent_vs_manual_pct": _nanmean(vm), "mean_agent_vs_static_pct": _nanmean(vs),
        "worse_than_manual": sum(_worse(c, "manual") for c in cells),
        "worse_than_static": sum(_worse(c, "static") for c in cells),
        "better_than_manual": sum(bool(c["agent_vs_manual_pct"] < 0
                                       and c["agent_vs_manual_pct"] < -2.0 * (c["agent_vs_manual_sem_pct"] or 0.0))
                                  for c in cells),
        "diverged_cells": sum(any(c["diverged"].values()) for c in cells),
        "worst_cell": {k: cells[worst][k] for k in ("condition", "trajectory", "mismatch", "agent_vs_manual_pct")},
        "best_cell": {k: cells[best][k] for k in ("condition", "trajectory", "mismatch", "agent_vs_manual_pct")},
    }


def report(groups: Sequence[GroupResult], matrix: Any, candidate: Any, static_name: str, wall_s: float,
           condition_names: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The JSON of a matrix run: ``{"agent", "static", "cells": [...], ...}`` with a units map (the
    summary None while no group has finished)."""
    cells = cell_records(groups, list(matrix.mismatches), condition_names)
    walls = {k: sum(g.wall_s[k] for g in groups) for k in ("manual", "static", "agent")}
    return {
        "agent": candidate.name, "static": static_name, "agent_kind": candidate.kind,
        "guard": candidate.guard is not None,
        "conditions": [(condition_names or {}).get(c, c) for c in matrix.conditions],
        "trajectories": list(matrix.trajectories),
        "mismatches": {k: {"mass_factor": v[0], "inertia_factor": v[1]} for k, v in matrix.mismatches.items()},
        "seed_list": [int(s) for s in matrix.seeds],
        "cells": cells, "summary": summary(cells) if cells else None,
        "wall_s": round(wall_s, 1), "flight_wall_s": {k: round(v, 1) for k, v in walls.items()},
        "units": UNITS,
    }


def heatmap(result: Mapping[str, Any], path: str | Path, clip_pct: float = 100.0) -> Path:
    """Two panels (agent vs manual, agent vs static): conditions down, trajectory x mismatch across,
    the paired mean change in % (blue better, red worse; colours clipped at +-``clip_pct``), each cell
    annotated with its value and the wins against manual."""
    import matplotlib.colors as mcolors
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure


    conds, trajs, mism = result["conditions"], result["trajectories"], list(result["mismatches"])
    index = {(c["condition"], c["trajectory"], c["mismatch"]): c for c in result["cells"]}
    columns = [(t, m) for t in trajs for m in mism]
    fig = Figure(figsize=(max(8.0, 0.62 * len(columns) + 3.0), 2 * (0.45 * len(conds) + 2.4)),
                 constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1)
    norm = mcolors.TwoSlopeNorm(vmin=-clip_pct, vcenter=0.0, vmax=clip_pct)
    for ax, against in zip(axes, ("manual", "static"), strict=True):
        grid = np.full((len(conds), len(columns)), np.nan)
        for i, cond in enumerate(conds):
            for j, (t, m) in enumerate(columns):
                cell = index.get((cond, t, m))
                if cell is not None and cell[f"agent_vs_{against}_pct"] is not None:
                    grid[i, j] = cell[f"agent_vs_{against}_pct"]
        image = ax.imshow(np.clip(grid, -clip_pct, clip_pct), cmap="RdBu_r", norm=norm, aspect="auto")
        for i, cond in enumerate(conds):
            for j, (t, m) in enumerate(columns):
                cell = index.get((cond, t, m))
                if cell is None or not np.isfinite(grid[i, j]):
                    continue
                text = f"{grid[i, j]:+.0f}"
                if against == "manual":
                    text += f"\n{cell['agent_wins_vs_manual']}/{cell['seeds']}"
                ax.text(j, i, text, ha="center", va="center", fontsize=6,
                        color="white" if abs(grid[i, j]) > 0.6 * clip_pct else "black")
        ax.set_yticks(range(len(conds)), conds, fontsize=7)
        ax.set_xticks(range(len(columns)), [f"{t}\n{m}" for t, m in columns], fontsize=6, rotation=90)
        for j in range(len(mism), len(columns), len(mism)):
            ax.axvline(j - 0.5, color="black", linewidth=0.8)
        seeds = result["cells"][0]["seeds"] if result["cells"] else 0
        what = "manual gains" if against == "manual" else str(result["static"])
        guard = " (with its run-time guard)" if result.get("guard") else ""
        wins = f"; below: seeds better than manual (of {seeds})" if against == "manual" else ""
        ax.set_title(f"{result['agent']}{guard} vs {what}: paired change of the RMSE of ||e_eta|| (%){wins}",
                     fontsize=8)
        fig.colorbar(image, ax=ax, label=f"change (%), clipped at +-{clip_pct:g}", shrink=0.8)
    return save_figure(fig, path)
