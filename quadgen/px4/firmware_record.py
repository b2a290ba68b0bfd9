"""The size and CPU record of a board's firmware with quadgen's module (bench/results/firmware_boards.json):
one row per board, built from the two linked images (quadgen/px4/firmware.py) and the Cortex-M4F
instruction counts of ``make firmware-check`` (quadgen/deploy/firmware/report.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from quadgen.px4.firmware import CPI_ASSUMED, RATE_HZ, Board

#: The generated object whose read-only data are the actor's weights (templates/c/quadgen_actor.c.j2).
ACTOR_OBJECT = "quadgen_actor.c.obj"
#: The firmware-check keys of one autopilot step without and with the actor (controller, observation,
#: gain law, guard; the actor's inference in the second).
STEP_KEY, AGENT_STEP_KEY = "instr_autopilot_step", "instr_autopilot_agent_step"
#: How many of the module's largest symbols the record lists.
TOP_SYMBOLS = 25


def cpu_share_pct(instructions: float | None, clock_hz: float, cpi: float = CPI_ASSUMED,
                  rate_hz: float = RATE_HZ) -> float | None:
    """Share of the core (%) that ``instructions`` per step take at ``rate_hz`` (cycles = instructions x cpi)."""
    if instructions is None:
        return None
    return round(100.0 * instructions * cpi * rate_hz / clock_hz, 3)


def mean_step_instructions(check: dict[str, Any] | None, steps_per_agent: int) -> float | None:
    """Instructions of the average controller period: the actor runs once every ``steps_per_agent``
    periods (the agent period, 0.05 s = 20 periods at 400 Hz), the autopilot step every period."""
    if not check or check.get(STEP_KEY) is None or check.get(AGENT_STEP_KEY) is None:
        return None
    return ((steps_per_agent - 1) * check[STEP_KEY] + check[AGENT_STEP_KEY]) / steps_per_agent


def read_check_report(path: Path | None) -> dict[str, Any] | None:
    """``make firmware-check``'s report.json (instruction counts, stack), or None when absent."""
    if path is None or not Path(path).is_file():
        return None
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def board_row(board: Board, px4: str, image: dict[str, Any], stock: dict[str, Any] | None,
              share: dict[str, Any], doubles: list[str], check: dict[str, Any] | None,
              tree_changes: list[str], builds: dict[str, Any], steps_per_agent: int = 20) -> dict[str, Any]:
    """One row of the record (the issue's fields first, then what explains them).  The CPU share is
    of the average period (:func:`mean_step_instructions`); the worst period is the one the actor runs in."""
    objects = share["objects"]
    text = sum(o["text"] for o in objects.values())
    data = sum(o["data"] for o in objects.values())
    bss = sum(o["bss"] for o in objects.values())
    weights = sum(s["bytes"] for s in share["symbols"] if s["object"] == ACTOR_OBJECT and s["section"] == "rodata")
    checks = (check or {}).get("checks", {})

    def instr(key: str) -> float | None:
        return (check or {}).get(key)

    return {
        "board": board.config, "linked": True, "image_b": image["image_b"],
        "flash_used_b": image["flash_used_b"], "flash_total_b": image["flash_total_b"],
        "ram_used_b": image["ram_used_b"], "ram_total_b": image["ram_total_b"],
        "stock_flash_used_b": stock["flash_used_b"] if stock else None,
        "module_text_b": text, "module_data_b": data, "actor_weights_b": weights,
        "cpu_share_400hz_pct": cpu_share_pct(mean_step_instructions(check, steps_per_agent), board.clock_hz),
        "px4": px4, "mcu": board.mcu, "clock_hz": board.clock_hz,
        "stock_ram_used_b": stock["ram_used_b"] if stock else None,
        "stock_image_b": stock["image_b"] if stock else None,
        "module_bss_b": bss, "module_flash_b": text + data,
        "module_flash_budget_b": 40960,
        "cpu_estimate": {"cpi_assumed": CPI_ASSUMED, "rate_hz": RATE_HZ, "steps_per_agent": steps_per_agent,
                         "worst_period_pct": cpu_share_pct(instr(AGENT_STEP_KEY), board.clock_hz),
                         "instructions_source": "make firmware-check (Cortex-M4F under QEMU)" if check else None,
                         **{k: cpu_share_pct(instr(f"instr_{k}"), board.clock_hz)
                            for k in ("controller_step", "actor", "autopilot_step", "autopilot_agent_step")},
                         "instructions": {k: instr(f"instr_{k}") for k in
                                          ("controller_step", "actor", "autopilot_step", "autopilot_agent_step")}},
        "stack_max_b": (check or {}).get("max_stack_bytes"),
        "stack_max_function": max(checks.values(), key=lambda c: c.get("max_stack_bytes") or 0,
                                  default={}).get("max_stack_function"),
        "double_precision_helpers": doubles,
        "module_objects": objects,
        "module_symbols_top": share["symbols"][:TOP_SYMBOLS],
        "tree_changes": tree_changes, "builds": builds,
    }


def merge_record(path: Path, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The record at ``path`` with ``rows`` replacing the rows of the same boards (other boards kept)."""
    old: dict[str, Any] = {}
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            old = {}
    boards = {r["board"]: r for r in old.get("boards", []) if isinstance(r, dict) and "board" in r}
    boards.update({r["board"]: r for r in rows})
    return {"boards": [boards[k] for k in sorted(boards)]}
