"""The PX4 comparison record as the table of docs/px4_sih.md ("The PX4 comparison: the matrix"), written
from ``bench/results/px4_vs_stock.json`` alone so that the page cannot drift from the record
(tests/test_px4_record_table.py compares them; ``python -m quadgen.px4.record_table`` prints it).

One row per vehicle and mission, in the matrix file's order (the nominal vehicle's missions first,
then each variant's): the position RMSE of stock, of quadgen's deployed controller without and with
the actor (ratio to stock in brackets) and of the paper's two, the median time to within 0.3 m, the
runs that lost control and the runs per cell.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from quadgen.model.params import load_params
from quadgen.px4.cells import CONTROLLER_CHOICES
from quadgen.px4.matrix import DEFAULT_MATRIX, load_matrix
from quadgen.px4.vehicle import sih_vehicle

#: The record's controllers in the table's columns.
COLUMNS = ("stock", "quadgen_static", "quadgen_agent", "paper", "paper_agent")
#: The head of the table.
HEAD = ("| vehicle | mission | stock m | quadgen static m (ratio) | quadgen agent m (ratio) | paper m | "
        "paper agent m | t 0.3 m s: stock / static / agent | lost: stock / static / agent | runs |\n"
        "|---|---|---|---|---|---|---|---|---|---|")


def _order(matrix: Path) -> list[tuple[str, str]]:
    """(variant, mission) in the matrix file's order."""
    m = load_matrix(matrix, sih_vehicle(load_params(), 0.05), CONTROLLER_CHOICES)
    out: list[tuple[str, str]] = []
    for c in m.cells:
        key = (c.variant.name, c.mission)
        if key not in out:
            out.append(key)
    return out


def _m(cell: dict[str, Any] | None, ratio: bool = False) -> str:
    if cell is None or cell.get("position_rmse_m") is None:
        return "-"
    text = f"{cell['position_rmse_m']:.3f}"
    if ratio and cell.get("position_rmse_vs_stock") is not None:
        text += f" ({cell['position_rmse_vs_stock']:.2f})"
    return text


def _t(cell: dict[str, Any] | None) -> str:
    if cell is None:
        return "-"
    t = cell.get("time_to_0p3m_s")
    return "never" if t is None else f"{t:.1f}"


def markdown_table(record: dict[str, Any], matrix: Path = DEFAULT_MATRIX) -> str:
    """The record's cells as the page's markdown table."""
    by: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for c in record["cells"]:
        by.setdefault((c.get("variant") or "nominal", c["mission"]), {})[c["controller"]] = c
    rows = [HEAD]
    for variant, mission in _order(matrix):
        got = by.get((variant, mission))
        if not got:
            continue
        stock, static, agent = (got.get(k) for k in COLUMNS[:3])
        steps = any(c.get("time_to_0p3m_s_runs") and any(v is not None for v in c["time_to_0p3m_s_runs"])
                    for c in (stock, static, agent) if c) or mission in ("square", "step_rtl")
        times = " / ".join(_t(c) for c in (stock, static, agent)) if steps else "-"
        lost = " / ".join("-" if c is None else str(c["lost_control_runs"]) for c in (stock, static, agent))
        runs = " / ".join("-" if c is None else str(c["runs"]) for c in (stock, static, agent))
        rows.append(f"| {variant} | {mission} | {_m(stock)} | {_m(static, True)} | {_m(agent, True)} | "
                    f"{_m(got.get('paper'))} | {_m(got.get('paper_agent'))} | {times} | {lost} | {runs} |")
    return "\n".join(rows) + "\n"
