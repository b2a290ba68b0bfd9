"""``quadgen px4 --matrix``: fly the whole PX4 comparison matrix (quadgen.px4.matrix) unattended, one
run at a time, and keep the record (quadgen.px4.record) whole after every run.

Each run's record is its own file under the runs folder (``<out stem>_runs/``, written atomically),
so an interrupted matrix resumes where it stopped: a cell's runs already there are not flown again.
A run that PX4's simulation lost before the controller flew (the estimator's position invalid on
the ground or in the first half metre of the take-off, SIH's sensors timing out under load; or the
harness could not start PX4) is kept, marked ``discarded`` with the reason, and flown again, at
most ``RETRIES`` times; the last attempt counts whatever happened.  docs/px4_sih.md, "The matrix".
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps
from quadgen.model.params import CONTROLLERS, Params, load_controller
from quadgen.px4 import run as px4run
from quadgen.px4.cells import agent_base, median_or_none
from quadgen.px4.faults_record import faults_record
from quadgen.px4.figure import ratio_figure
from quadgen.px4.lock import exclusive
from quadgen.px4.matrix import CellSpec, Matrix
from quadgen.px4.missions import MISSIONS
from quadgen.px4.record import build_record
from quadgen.px4.record_table import markdown_table
from quadgen.px4.tree import Px4Tree
from quadgen.px4.vehicle import sih_vehicle

#: Re-flights of a run the simulation lost before the controller flew.
RETRIES = 2
#: Take-off height below which a position-invalid failsafe is the estimator's, not the controller's.
START_HEIGHT_M = 0.5


def runs_folder(out: Path) -> Path:
    return out.with_name(out.stem + "_runs")


def sim_start_failure(rec: dict[str, Any]) -> str | None:
    """Why a run was lost to the simulation or to this harness rather than flown by the controller
    (None: it was flown): the harness could not run PX4; the estimator lost its position before the
    take-off left the ground; or the harness's own Offboard stream paused (the machine starved it)
    long enough for PX4 to count the link as lost, so the controller was given a failsafe instead of
    the mission."""
    if rec.get("result") == "harness_error":
        return f"harness: {rec.get('error')}"
    window = rec.get("mission", {}).get("phases", {}).get("offboard", {})
    gap, rate = window.get("stream_max_gap_s"), window.get("stream_hz")
    load = f"(PX4 time; the machine's load was {rec.get('load_1min')})"
    if gap is not None and gap > px4run.MAX_STREAM_GAP_S:
        return f"the harness's Offboard stream paused {gap} s {load}"
    if rate is not None and rate < px4run.MIN_STREAM_HZ:
        return f"the harness's Offboard stream ran at {rate} Hz {load}"
    takeoff = rec.get("mission", {}).get("phases", {}).get("takeoff", {})
    if takeoff.get("ok") or (takeoff.get("max_height_m") or 0.0) >= START_HEIGHT_M:
        return None
    for fs in rec.get("failsafes") or []:
        if any("local_position_invalid" in c for c in fs.get("cause", [])):
            return f"estimator lost the position at take-off (failsafe at {fs['t']} s: {', '.join(fs['cause'])})"
    return None


def load_runs(folder: Path) -> list[dict[str, Any]]:
    """Every run record in ``folder`` (unreadable files are reported and skipped: they are flown again)."""
    out = []
    for p in sorted(folder.glob("*.json")):
        try:
            rec = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            print(f"quadgen px4: {p.name}: unreadable ({exc}), flown again", file=sys.stderr)
            continue
        rec["_file"] = p.name
        if "__discarded" in p.name and not rec.get("discarded"):
            rec["discarded"] = "discarded (by its file name)"
        out.append(rec)
    return out


def spec_of(cell: CellSpec, build: Path, stock_build: Path, startup: list[str], nominal_sih: dict[str, float],
            params: Params) -> px4run.RunSpec:
    """The RunSpec of one run of ``cell``."""
    sih = cell.variant.overrides(nominal_sih)
    if cell.controller == "stock":
        return px4run.RunSpec("stock", cell.variant.lag_s, stock_build, [], [], sih=sih, changes=cell.variant.changes)
    named = agent_base(cell.controller) or cell.controller
    own = load_controller(named, params.vehicle) if named in CONTROLLERS else None
    return px4run.RunSpec(cell.controller, cell.variant.lag_s, build, startup, ["quadgen_rl status"], own, sih,
                          cell.variant.changes)


def run_matrix(matrix: Matrix, tree: Px4Tree, build: Path, module_ok: bool, startup: list[str], params: Params,
               out: Path, a: Any, px4_version: str | None) -> int:
    """Fly every missing run of ``matrix`` (quadgen's runs on the module build ``build``, handed control
    with the pxh lines ``startup``); write the record to ``out`` after each.  Exit status: 0 every kept
    run passed its checks, 1 one did not (see the record)."""
    say = lambda s: print(f"quadgen px4: {s}", flush=True)  # noqa: E731
    folder = runs_folder(out)
    folder.mkdir(parents=True, exist_ok=True)
    workroot = a.keep.resolve() if a.keep else Path(tempfile.mkdtemp(prefix="px4_matrix-"))
    nominal_sih = sih_vehicle(params, 0.05)
    speed = a.speed if a.speed is not None else matrix.speed
    runs = load_runs(folder)
    for r in runs:              # runs kept by an older harness that this one counts as lost to it
        why = None if r.get("discarded") else sim_start_failure(r)
        if why is not None and "__discarded" not in r["_file"]:
            name = r["_file"].replace(".json", "__discarded_reclassified.json")
            old = r.pop("_file")
            write_text(folder / name, dumps(r | {"discarded": why}, indent=1) + "\n")
            (folder / old).unlink()
            r.update(discarded=why, _file=name)
            say(f"{name}: discarded ({why}), flown again")

    fault_matrix = all(MISSIONS[c.mission].fault for c in matrix.cells)
    builder = faults_record if fault_matrix else build_record

    def write_record() -> dict[str, Any]:
        kept = [r for r in runs if not r.get("discarded")]
        rec = builder(runs, px4_version, matrix=Path(matrix.source).name, runs_per_cell=matrix.runs,
                           speed=speed, runs_folder=folder.name, flown_runs=len(kept),
                           discarded_runs=[{"file": r.get("_file"), "why": r["discarded"]}
                                           for r in runs if r.get("discarded")],
                           median_achieved_speed=median_or_none([r.get("achieved_speed") for r in kept]),
                           median_run_wall_s=median_or_none([r.get("wall_s") for r in kept]),
                           load_1min=[min(_vals(kept, "load_1min"), default=None),
                                      max(_vals(kept, "load_1min"), default=None)])
        write_text(out, dumps(rec, indent=2) + "\n")
        return rec

    todo = [(cell, i) for cell in matrix.cells for i in range(matrix.runs)
            if not any(r.get("_file", "").startswith(f"{cell.key}__{i}.") for r in runs)]
    if getattr(a, "record_only", False):
        todo = []                    # the record of the runs there, nothing flown
    say(f"matrix {matrix.source}: {len(matrix.cells)} cells x {matrix.runs} runs, {len(todo)} runs to fly "
        f"at speed {speed:g}; runs in {folder}")
    for n, (cell, i) in enumerate(todo, 1):
        if cell.controller != "stock" and not module_ok:
            say(f"{cell.key} run {i + 1}: skipped, the module did not build")
            continue
        plan = MISSIONS[cell.mission]
        window = plan.offboard_window(params)
        cfg = plan.mission_config(params, a.hold, speed, a.instance)
        spec = spec_of(cell, build, tree.stock_build, startup, nominal_sih, params)
        for attempt in range(RETRIES + 1):
            say(f"[{n}/{len(todo)}] {cell.mission} / {cell.variant.name} / {cell.controller}, run {i + 1}"
                + (f" (again: {attempt})" if attempt else ""))
            t0, load = time.monotonic(), os.getloadavg()[0]
            with exclusive(a.lock, say):
                rec, _ = px4run.fly_run(spec, params, window, cfg, workroot, say, plan)
            rec.update(variant=cell.variant.name, cell=cell.key, run=i, wall_s=round(time.monotonic() - t0, 1),
                       load_1min=round(load, 2))
            why = sim_start_failure(rec) if attempt < RETRIES else None
            name = f"{cell.key}__{i}.json" if why is None else f"{cell.key}__{i}__discarded{attempt}.json"
            if why is not None:
                rec["discarded"] = why
                say(f"  discarded: {why}")
            write_text(folder / name, dumps(rec, indent=1) + "\n")
            rec["_file"] = name
            runs.append(rec)
            write_record()
            if why is None:
                failed = [k for k, v in rec["checks"].items() if not v]
                say(f"  {'passed' if rec['passed'] else f'FAILED {failed}'} ({rec['wall_s']} s wall)")
                break
    record = write_record()
    kept = [r for r in runs if not r.get("discarded")]
    if fault_matrix:
        for row in record["faults"]:
            say(f"{row['fault']:9s} {row['phase']:10s} {row['controller']:8s} runs {row['runs']} failsafe "
                f"{row['failsafe']}; lost {row['lost_control_runs']} landed {row['landed_and_disarmed_runs']} "
                f"max tilt {row['max_tilt_deg']} deg")
        acc = record["acceptance"]["quadgen_survives_every_fault_stock_survives"]
        say(f"quadgen survives every fault stock survives: {'yes' if acc['holds'] else 'NO'}; wrote {out}")
        return 0 if kept and all(r.get("passed") for r in kept) else 1
    ratio_figure(record["cells"], out.with_suffix(".png"))
    write_text(out.with_suffix(".md"), markdown_table(record, Path(matrix.source)))
    for c in record["cells"]:
        say(f"{c['mission']:12s} {c.get('variant', 'nominal'):12s} {c['controller']:14s} runs {c['runs']} "
            f"lost {c['lost_control_runs']} landed {c['landed_and_disarmed_runs']} pos {c['position_rmse_m']} m "
            f"t0.3 {c['time_to_0p3m_s']} s" + (f"  x{c['position_rmse_vs_stock']}" if "position_rmse_vs_stock" in c
                                               else ""))
    say(f"median quadgen / stock position RMSE: {record['median_position_rmse_vs_stock']}; acceptance: "
        + ", ".join(f"{k} {'yes' if v['holds'] else 'NO'}" for k, v in record["acceptance"].items()))
    say(f"wrote {out}, {out.with_suffix('.png')} and {out.with_suffix('.md')}")
    kept = [r for r in runs if not r.get("discarded")]
    return 0 if kept and all(r.get("passed") for r in kept) else 1


def _vals(runs: list[dict[str, Any]], key: str) -> list[float]:
    return [r[key] for r in runs if isinstance(r.get(key), (int, float))]
