"""docs/px4_sih.md's comparison table is the record's (quadgen/px4/record_table.py): a re-flown cell
that is not written into the page fails here."""

from __future__ import annotations

import json
from pathlib import Path

from quadgen.px4.record_table import HEAD, markdown_table

ROOT = Path(__file__).resolve().parents[1]


def test_the_page_shows_the_record() -> None:
    record = json.loads((ROOT / "bench" / "results" / "px4_vs_stock.json").read_text())
    table = markdown_table(record)
    page = (ROOT / "docs" / "px4_sih.md").read_text()
    assert table in page + "\n", "docs/px4_sih.md's table differs from the record's (bench/results/px4_vs_stock.md)"
    assert (ROOT / "bench" / "results" / "px4_vs_stock.md").read_text() == table
    rows = table.splitlines()[2:]
    assert len(rows) == 26 and all(r.count("|") == 11 for r in rows)


def test_missing_cells_and_figures_are_dashes() -> None:
    cell = {"variant": "nominal", "mission": "square", "controller": "stock", "position_rmse_m": 0.4,
            "time_to_0p3m_s": None, "time_to_0p3m_s_runs": [None], "lost_control_runs": 1, "runs": 3}
    table = markdown_table({"cells": [cell]})
    row = "| nominal | square | 0.400 | - | - | - | - | never / - / - | 1 / - / - |"
    assert table.startswith(HEAD) and row in table
