"""The benchmark's runs grouped into cells (mission x vehicle x controller) with medians over runs:
the record of the PX4 comparison (``bench/results/px4_vs_stock.json``, docs/px4_sih.md).

A cell's figures are medians over its runs; ``time_to_0p3m_s`` is the median over runs of each
run's median over its steps (None where the median run never stays within 0.3 m, and for a
mission without steps); the position RMSE is that of the steps' settled windows for a step mission
(3 s after each switch to the next one), of the whole Offboard window for the circle and the
figure-eight, and of the tracking of PX4's own setpoint in the scored phase otherwise (Hold after
take-off; the link loss from Offboard to the failsafe's Hold), from 2 s after the phase starts.
``time_to_0p3m_s`` counts from the switch until the vehicle stays within 0.3 m;
``first_within_0p3m_s`` until it first gets there; ``overshoot_m`` is the median of the runs'
median overshoot along the step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadgen.model.params import CONTROLLERS, DEPLOYED
from quadgen.px4.missions import MISSIONS

#: ``agent+NAME``: the baked actor on top of the named controller NAME's gains (the module with
#: those QG_* values and QG_ACTOR_EN 1); plain ``agent``: on the ``--params`` gains (the paper's by
#: default, the gains the shipped actor was trained around).
AGENT_ON = "agent+"
#: What ``--controller`` names: PX4's own chain, the baked agent, quadgen's named controllers with
#: the actor off, and the agent on each of them but the paper's.
CONTROLLER_CHOICES: tuple[str, ...] = ("stock", "agent", *CONTROLLERS,
                                       *(AGENT_ON + c for c in CONTROLLERS if c != "paper"))
#: PX4's own chain with the gains of its attitude autotuner (``--autotuned FILE``; quadgen.px4.autotune).
STOCK_AUTOTUNE = "stock_autotune"
#: The controllers that are PX4's own chain (no quadgen module, no QG_* parameters).
STOCK_CONTROLLERS: tuple[str, ...] = ("stock", STOCK_AUTOTUNE)
#: Benchmark run names -> the record's controller names: ``quadgen_static`` and ``quadgen_agent`` are
#: the deployed controller without and with the actor; ``paper`` and ``paper_agent`` the paper's.
CONTROLLER_NAMES: dict[str, str] = {"stock": "stock", STOCK_AUTOTUNE: STOCK_AUTOTUNE,
                                    DEPLOYED: "quadgen_static", "manual": "quadgen_static",
                                    AGENT_ON + DEPLOYED: "quadgen_agent", "agent": "paper_agent",
                                    "paper": "paper"}


def agent_base(name: str) -> str | None:
    """The named controller an ``agent+NAME`` run flies the actor on (None: not such a run)."""
    return name.removeprefix(AGENT_ON) if name.startswith(AGENT_ON) else None


def median_or_none(values: list[float | None], none_is_inf: bool = False, digits: int = 4) -> float | None:
    """Median rounded to ``digits``; None entries dropped, or with ``none_is_inf`` counted as never
    (then None when the median is never)."""
    vals = [math.inf if v is None else v for v in values] if none_is_inf else [v for v in values if v is not None]
    if not vals:
        return None
    m = float(np.median(vals))
    return round(m, digits) if math.isfinite(m) else None


def _spread(values: list[float | None]) -> list[float] | None:
    vals = [v for v in values if v is not None]
    return [round(min(vals), 4), round(max(vals), 4)] if vals else None


def run_figures(run: dict[str, Any]) -> dict[str, float | None]:
    """One run's headline figures (the mission's ``score`` part, quadgen.px4.missions; the attitude
    error over the same part: the Offboard window, or the scored phase)."""
    steps = run.get("steps") or {}
    circle = run.get("offboard") or run.get("circle") or {}    # "circle": records made before missions
    plan = MISSIONS.get(run.get("mission_name", "circle"))
    phase = (run.get("phase_figures") or {}).get(plan.score) if plan is not None and plan.score != "window" else None
    att = run.get("att_err_rmse_rad")
    if phase is not None:
        pos, truth = phase.get("position_rmse_m"), phase.get("position_rmse_truth_m")
        att = phase.get("att_err_rmse_rad")
        t03 = first = over = None
    elif steps.get("steps"):
        pos, truth = steps.get("median_settled_rmse_m"), steps.get("median_settled_rmse_truth_m")
        t03, first, over = (steps.get(k) for k in ("median_time_to_0p3m_s", "median_first_within_0p3m_s",
                                                    "median_overshoot_m"))
    else:
        pos, truth = circle.get("position_rms_m"), circle.get("position_rms_true_m")
        t03 = first = over = None
    return {"position_rmse_m": pos, "position_rmse_truth_m": truth, "time_to_0p3m_s": t03,
            "first_within_0p3m_s": first, "overshoot_m": over,
            "att_err_rmse_rad": att, "max_tilt_deg": run.get("max_tilt_deg"),
            "saturated_share": run.get("saturated_share")}


def cells(result: dict[str, Any], mission: str | None = None) -> list[dict[str, Any]]:
    """The runs of benchmark results as cells of the record; ``mission`` names the mission of runs
    that do not say (records made before missions had names)."""
    groups: dict[tuple[str, str, float, tuple[tuple[str, float], ...]], list[dict[str, Any]]] = {}
    for r in result.get("runs", []):
        if "skipped" in r or r.get("discarded"):
            continue
        changes = (("changes", "; ".join(r["changes"])),) if r.get("changes") else ()
        key = (r.get("mission_name") or mission or "circle", CONTROLLER_NAMES.get(r["gains"], r["gains"]),
               r["motor_lag_s"], tuple(sorted((r.get("sih_overrides") or {}).items())) + changes)
        groups.setdefault(key, []).append(r)
    out = []
    for (mission, controller, lag, sih), runs in groups.items():
        figs = [run_figures(r) for r in runs]
        cell: dict[str, Any] = {
            "mission": mission, "vehicle": {"SIH_T_TAU": lag, **dict(sih)},
            **({"variant": runs[0]["variant"]} if runs[0].get("variant") else {}),
            "controller": controller,
            "runs": len(runs), "lost_control_runs": sum(bool(r.get("lost_control")) for r in runs),
            "landed_and_disarmed_runs": sum(bool(r.get("landed_and_disarmed")) for r in runs),
            "passed_runs": sum(bool(r.get("passed")) for r in runs),
        }
        for key in ("position_rmse_m", "position_rmse_truth_m", "att_err_rmse_rad", "max_tilt_deg",
                    "saturated_share", "overshoot_m"):
            cell[key] = median_or_none([f[key] for f in figs])
            cell[f"{key}_spread"] = _spread([f[key] for f in figs])
        cell["time_to_0p3m_s"] = median_or_none([f["time_to_0p3m_s"] for f in figs], none_is_inf=True)
        cell["time_to_0p3m_s_runs"] = [f["time_to_0p3m_s"] for f in figs]
        cell["first_within_0p3m_s"] = median_or_none([f["first_within_0p3m_s"] for f in figs], none_is_inf=True)
        out.append(cell)
    return out
