"""The record of the fault matrix (bench/results/px4_faults.json): per fault, context and controller,
the runs, PX4's failsafe (the modes it flew after the fault), loss of control, landing, tilt; and the
acceptance: quadgen survives every fault that stock survives (docs/px4_sih.md, "Faults")."""

from __future__ import annotations

from collections import Counter
from typing import Any

from quadgen.px4.cells import median_or_none
from quadgen.px4.faults import NOT_INJECTABLE, fault_of
from quadgen.px4.missions import MISSIONS

#: Seconds before the harness's fault time that a failsafe in the ULog still counts as its reaction
#: (the ULog's clock and the MAVLink time the harness reads differ by up to a stream period or two).
CLOCK_SLACK_S = 0.5


def _failsafe(run: dict[str, Any]) -> str:
    """PX4's reaction to the fault: the failsafes the ULog shows from the fault on (the navigation
    state PX4 chose and the causes it gives), else the modes it flew, else "none"."""
    fault = run.get("mission", {}).get("phases", {}).get("fault", {})
    t_fault = fault.get("t")
    seen = [f for f in run.get("failsafes") or [] if t_fault is not None and f.get("t", -1) >= t_fault - CLOCK_SLACK_S]
    if seen:
        return "; ".join(f"{f.get('nav_state')} ({', '.join(f.get('cause') or ['?'])})" for f in seen)
    modes = fault.get("modes_after") or []
    return " -> ".join(modes) if modes else "none"


def fault_rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (fault, context, controller) of the kept runs."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in runs:
        if r.get("discarded"):
            continue
        plan = MISSIONS.get(r.get("mission_name", ""))
        if plan is None or plan.fault is None:
            continue
        controller = "stock" if r.get("gains") == "stock" else "quadgen"   # quadgen: what the module flew
        groups.setdefault((plan.fault, str(plan.fault_context), controller), []).append(r)
    rows = []
    for (fault, context, controller), rs in sorted(groups.items()):
        seen = Counter(_failsafe(r) for r in rs)
        rows.append({
            "fault": fault, "phase": context, "controller": controller, "controller_flown": rs[0].get("gains"),
            "runs": len(rs), "failsafe": seen.most_common(1)[0][0], "failsafes_seen": dict(seen),
            "lost_control_runs": sum(bool(r.get("lost_control")) for r in rs),
            "landed_and_disarmed_runs": sum(bool(r.get("landed_and_disarmed")) for r in rs),
            "max_tilt_deg": max((r["max_tilt_deg"] for r in rs if r.get("max_tilt_deg") is not None), default=None),
            "median_max_tilt_deg": median_or_none([r.get("max_tilt_deg") for r in rs], digits=3),
            "passed_runs": sum(bool(r.get("passed")) for r in rs),
            "description": fault_of(fault).description,
        })
    return rows


def survives(row: dict[str, Any]) -> bool:
    """Every run of the row landed and disarmed without a loss of control."""
    return row["runs"] > 0 and row["lost_control_runs"] == 0 and row["landed_and_disarmed_runs"] == row["runs"]


def faults_record(runs: list[dict[str, Any]], px4: str | None, **meta: Any) -> dict[str, Any]:
    """The whole record: rows, what SIH cannot inject, and the acceptance per (fault, context)."""
    rows = fault_rows(runs)
    by = {(r["fault"], r["phase"], r["controller"]): r for r in rows}
    verdicts = []
    for (fault, phase, controller), row in sorted(by.items()):
        if controller != "stock":
            continue
        q = by.get((fault, phase, "quadgen"))
        verdicts.append({"fault": fault, "phase": phase, "stock_survives": survives(row),
                         "quadgen_survives": q is not None and survives(q),
                         "same_failsafe": q is not None and q["failsafe"] == row["failsafe"]})
    holds = all(v["quadgen_survives"] for v in verdicts if v["stock_survives"]) and bool(verdicts)
    return {"px4": px4, **meta, "faults": rows, "not_injectable": NOT_INJECTABLE,
            "acceptance": {"quadgen_survives_every_fault_stock_survives": {"holds": holds, "cells": verdicts}}}
