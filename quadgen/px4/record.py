"""The PX4 comparison's record (``bench/results/px4_vs_stock.json``) from the runs of ``quadgen px4``:
the cells (quadgen.px4.cells), each quadgen cell's ratio to stock PX4 on the same mission and
vehicle, the medians over cells, and the acceptance of the comparison as measured (docs/px4_sih.md).
"""

from __future__ import annotations

from typing import Any

from quadgen.model.params import DEPLOYED
from quadgen.px4.cells import CONTROLLER_NAMES, cells, median_or_none

#: The record's name of the controller quadgen deploys (the module's defaults).
SHIPPED = CONTROLLER_NAMES[DEPLOYED]
#: The record's names of the deployed controller, without and with the actor: the runs the
#: comparison's acceptance is about.
DEPLOYED_NAMES = (SHIPPED, "quadgen_agent")
#: Each agent and the static set it flies on (the pairs of "agent <= static of the same controller").
AGENT_PAIRS = {"quadgen_agent": SHIPPED, "paper_agent": CONTROLLER_NAMES["paper"]}
#: Motor lags at which no quadgen run may lose control at all (s).
HARD_LAGS_S = (0.08, 0.12)
#: The median over cells of quadgen / stock position RMSE the comparison asks for.
TARGET_MEDIAN_RATIO = 0.8


def _same_cell(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a["mission"] == b["mission"] and a["vehicle"] == b["vehicle"]


def with_ratios(cell_list: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each quadgen cell with ``position_rmse_vs_stock`` (where both have one), stock's time to 0.3 m and
    whether stock lost control in any run of the same mission and vehicle."""
    for c in cell_list:
        stock = next((s for s in cell_list if s["controller"] == "stock" and _same_cell(s, c)), None)
        if stock is None or c["controller"] == "stock":
            continue
        if c["position_rmse_m"] is not None and stock["position_rmse_m"]:
            c["position_rmse_vs_stock"] = round(c["position_rmse_m"] / stock["position_rmse_m"], 3)
        c["stock_time_to_0p3m_s"] = stock["time_to_0p3m_s"]
        c["stock_lost_control_runs"] = stock["lost_control_runs"]
    return cell_list


def acceptance(cell_list: list[dict[str, Any]]) -> dict[str, Any]:
    """The comparison's acceptance, as measured on these cells (each item: holds, and where not, the
    cells that break it)."""
    # The deployed controller, with and without the actor; the paper's (the reproduction) is reported apart.
    quadgen = [c for c in cell_list if c["controller"] in DEPLOYED_NAMES]
    reproduction = [c for c in cell_list if c["controller"] not in DEPLOYED_NAMES and c["controller"] != "stock"]

    def item(bad: list[dict[str, Any]]) -> dict[str, Any]:
        return {"holds": not bad, "failing_cells": [f"{c['mission']} {c['vehicle']} {c['controller']}" for c in bad]}
    out = {
        "reproduction_controllers_lost_control": item([c for c in reproduction if c["lost_control_runs"]])
        | {"note": "the paper's gains (paper, paper_agent): reported, not required"},
        "every_quadgen_run_landed_and_disarmed": item(
            [c for c in quadgen if c["landed_and_disarmed_runs"] < c["runs"]]),
        "no_quadgen_loss_where_stock_holds": item(
            [c for c in quadgen if c["lost_control_runs"] and not c.get("stock_lost_control_runs")]),
        "no_quadgen_loss_at_80_120ms": item(
            [c for c in quadgen if c["lost_control_runs"] and c["vehicle"].get("SIH_T_TAU") in HARD_LAGS_S]),
    }
    shipped = [c for c in quadgen if c["controller"] == SHIPPED and not c.get("stock_lost_control_runs")]
    out["shipped_rmse_le_stock_every_cell"] = item(
        [c for c in shipped if c.get("position_rmse_vs_stock") is None or c["position_rmse_vs_stock"] > 1.0])
    ratios = [c["position_rmse_vs_stock"] for c in shipped if c.get("position_rmse_vs_stock") is not None]
    med = median_or_none(ratios, digits=3)
    out["shipped_median_ratio"] = {"holds": med is not None and med <= TARGET_MEDIAN_RATIO, "value": med,
                                   "target": TARGET_MEDIAN_RATIO, "cells": len(ratios)}
    stepped = [c for c in shipped if c.get("stock_time_to_0p3m_s") is not None or c["time_to_0p3m_s"] is not None]
    out["shipped_time_to_0p3m_le_stock"] = item(
        [c for c in stepped if c["time_to_0p3m_s"] is None
         or (c["stock_time_to_0p3m_s"] is not None and c["time_to_0p3m_s"] > c["stock_time_to_0p3m_s"])])
    for key, agent_name in (("agent_le_static_median", "quadgen_agent"), ("paper_agent_le_paper_median",
                                                                          "paper_agent")):
        static = AGENT_PAIRS[agent_name]
        pairs = []
        for a in (c for c in cell_list if c["controller"] == agent_name and c["position_rmse_m"] is not None):
            s = next((c for c in cell_list if c["controller"] == static and _same_cell(a, c)), None)
            if s is not None and s["position_rmse_m"]:
                pairs.append(a["position_rmse_m"] / s["position_rmse_m"])
        med = median_or_none(pairs, digits=3)
        out[key] = {"holds": med is not None and med <= 1.0, "value": med, "cells": len(pairs), "agent": agent_name,
                    "static": static}
    return out


def build_record(runs: list[dict[str, Any]], px4: str | None, **extra: Any) -> dict[str, Any]:
    """The record of ``runs`` (each a run record of quadgen.px4.run, with ``mission_name``)."""
    cell_list = with_ratios(cells({"runs": runs}))
    shipped = [c["position_rmse_vs_stock"] for c in cell_list
               if c["controller"] == SHIPPED and "position_rmse_vs_stock" in c]
    return {"px4": px4, **extra, "shipped_controller": SHIPPED, "cells": cell_list,
            "median_position_rmse_vs_stock": median_or_none(shipped, digits=3), "acceptance": acceptance(cell_list)}
