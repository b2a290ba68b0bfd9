"""The sweep's table: per trial its figures, per group (a trial id without the seed) the mean, the
standard error over the training seeds and the wins against the static optimum.

Figures are those of `quadgen evaluate` (section 5.2-5.3 of the paper): RMSE of ||e_eta|| of the manual
gains, the static optimum and the RL-tuned gains on the same seeded flights, the change against manual
and against static, and the paired per-seed change against static (mean, standard error, flights won).
A trial *wins* against static when its mean tuned RMSE is below the static optimum's on the same seeds.
Written as ``DIR/summary.json`` (everything, including errors and tracebacks) and ``DIR/summary.csv``
(one row per trial).
"""

from __future__ import annotations

import csv
import io
import math
from datetime import datetime
from typing import Any

from quadgen.sweep.records import SweepFolder, clean, write_json_atomic, write_text_atomic
from quadgen.sweep.trial import TABLE_FIGURES, TRAIN_FIGURES, now_iso

#: Figures whose mean and standard error over a group's trials the summary gives.
GROUP_FIGURES = ("tuned_rmse", "change_pct", "tuned_vs_static_pct", "static_rmse", "manual_rmse", "episodes",
                 "holdout_tuned_rmse", "holdout_change_pct", "holdout_tuned_vs_static_pct")


def mean_sem(values: list[float]) -> tuple[float | None, float | None]:
    """Mean and standard error of the mean (None where undefined: no value, or one for the error)."""
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not vals:
        return None, None
    m = sum(vals) / len(vals)
    if len(vals) < 2:
        return m, None
    var = sum((v - m) ** 2 for v in vals) / (len(vals) - 1)
    return m, math.sqrt(var / len(vals))


def _wins(rows: list[dict[str, Any]], prefix: str = "") -> tuple[int, int]:
    paired = [r for r in rows if r.get(f"{prefix}tuned_rmse") is not None and r.get(f"{prefix}static_rmse") is not None]
    return sum(r[f"{prefix}tuned_rmse"] < r[f"{prefix}static_rmse"] for r in paired), len(paired)


def trial_rows(trials: list[dict[str, Any]], folder: SweepFolder) -> list[dict[str, Any]]:
    """One row per planned trial: its spec's id, group, seed and axes, and its record (or "pending")."""
    rows = []
    for t in trials:
        rec = folder.record(t["id"]) or {"status": "pending"}
        rows.append({"id": t["id"], "group": t["group"], "seed": t["seed"], "scenario": t["scenario"]["label"],
                     "config": t["config_label"], "axes": t.get("axes", {}), **rec})
    return rows


def group_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(r["group"], []).append(r)
    out = []
    for name, members in groups.items():
        ok = [r for r in members if r.get("status") == "ok"]
        g: dict[str, Any] = {"group": name, "trials": len(members), "ok": len(ok),
                             "failed": sum(r.get("status") == "error" for r in members),
                             "seeds": [r["seed"] for r in ok]}
        for fig in GROUP_FIGURES:
            if any(r.get(fig) is not None for r in ok):
                g[f"{fig}_mean"], g[f"{fig}_sem"] = mean_sem([r.get(fig) for r in ok])
        g["wins_vs_static"], g["compared_with_static"] = _wins(ok)
        if any(r.get("holdout_tuned_rmse") is not None for r in ok):
            g["holdout_wins_vs_static"], g["holdout_compared_with_static"] = _wins(ok, "holdout_")
        out.append(g)
    return out


def best_trial(rows: list[dict[str, Any]], metric: str, mode: str) -> dict[str, Any] | None:
    ok = [r for r in rows if r.get("status") == "ok" and r.get(metric) is not None]
    if not ok:
        return None
    pick = min if mode == "min" else max
    r = pick(ok, key=lambda r: r[metric])
    return {"id": r["id"], "metric": metric, "value": r[metric], "axes": r.get("axes", {})}


def span_s(rows: list[dict[str, Any]]) -> float | None:
    """Seconds from the first trial's start to the last trial's end (over every attempt on record)."""
    starts = [datetime.fromisoformat(r["started_at"]) for r in rows if r.get("started_at")]
    ends = [datetime.fromisoformat(r["finished_at"]) for r in rows if r.get("finished_at")]
    return (max(ends) - min(starts)).total_seconds() if starts and ends else None


def build_summary(name: str, rows: list[dict[str, Any]], extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The summary: counts, ``span_s``, ``extra`` (e.g. this run's wall time), groups and trials."""
    counts = {s: sum(r.get("status") == s for r in rows) for s in ("ok", "error", "pending")}
    return {"sweep": name, "written_at": now_iso(), "complete": counts["ok"] == len(rows) and bool(rows),
            "counts": counts, "span_s": span_s(rows), **(extra or {}), "groups": group_rows(rows), "trials": rows}


def _csv_columns(rows: list[dict[str, Any]]) -> list[str]:
    axes = sorted({k for r in rows for k in r.get("axes", {})})
    figs = list(TRAIN_FIGURES) + list(TABLE_FIGURES)
    if any("holdout_tuned_rmse" in r for r in rows):
        figs += [f"holdout_{k}" for k in TABLE_FIGURES]
    return ["id", "group", "seed", "scenario", "config", *axes, "status", *figs, "wall_s", "host", "error"]


def to_csv(rows: list[dict[str, Any]]) -> str:
    cols = _csv_columns(rows)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        flat = {**clean(r), **{k: clean(v) for k, v in r.get("axes", {}).items()}}
        w.writerow({k: "" if flat.get(k) is None else flat[k] for k in cols})
    return buf.getvalue()


def write_summary(folder: SweepFolder, summary: dict[str, Any]) -> None:
    write_json_atomic(folder.root / "summary.json", summary)
    write_text_atomic(folder.root / "summary.csv", to_csv(summary["trials"]))


def _pct(value: float | None, sem: float | None = None) -> str:
    if value is None:
        return "—"
    return f"{value:+.2f} %" if sem is None else f"{value:+.2f} ± {sem:.2f} %"


def _rmse(value: float | None, sem: float | None = None) -> str:
    if value is None:
        return "—"
    return f"{value:.3e}" if sem is None else f"{value:.3e} ± {sem:.1e}"


def format_table(summary: dict[str, Any]) -> str:
    """The console table: trials, then groups, then the errors of failed trials."""
    c = summary["counts"]
    w = max([len(r["id"]) for r in summary["trials"]] + [len(g["group"]) for g in summary["groups"]] + [12])
    lines = [f"sweep {summary['sweep']}: {len(summary['trials'])} trials, {c['ok']} ok, {c['error']} failed, "
             f"{c['pending']} not run", "",
             f"{'trial':{w}s} {'status':7s} {'episodes':>8s} {'tuned RMSE':>10s} {'vs manual':>10s} "
             f"{'vs static':>10s} {'per seed vs static (won)':>28s} {'wall':>7s}"]
    for r in summary["trials"]:
        paired = ""
        if (r.get("tuned_vs_static_seeds") or 0) > 1:
            paired = (f"{_pct(r.get('tuned_vs_static_mean_pct'), r.get('tuned_vs_static_sem_pct'))} "
                      f"({r.get('tuned_vs_static_wins')}/{r.get('tuned_vs_static_seeds')})")
        wall = f"{r['wall_s']:.0f} s" if r.get("wall_s") is not None else ""
        episodes = str(r.get("episodes", "")) if r.get("status") == "ok" else ""
        lines.append(f"{r['id']:{w}s} {r.get('status', ''):7s} {episodes:>8s} {_rmse(r.get('tuned_rmse')):>10s} "
                     f"{_pct(r.get('change_pct')):>10s} {_pct(r.get('tuned_vs_static_pct')):>10s} "
                     f"{paired:>28s} {wall:>7s}")
    lines += ["", f"{'group':{w}s} {'ok':>5s} {'tuned RMSE (mean ± se)':>22s} {'vs manual':>17s} "
                  f"{'vs static':>17s} {'wins vs static':>15s}"]
    for g in summary["groups"]:
        wins = f"{g['wins_vs_static']} of {g['compared_with_static']}" if g["compared_with_static"] else "—"
        lines.append(f"{g['group']:{w}s} {g['ok']:>2d}/{g['trials']:<2d} "
                     f"{_rmse(g.get('tuned_rmse_mean'), g.get('tuned_rmse_sem')):>22s} "
                     f"{_pct(g.get('change_pct_mean'), g.get('change_pct_sem')):>17s} "
                     f"{_pct(g.get('tuned_vs_static_pct_mean'), g.get('tuned_vs_static_pct_sem')):>17s} {wins:>15s}")
        if g.get("holdout_compared_with_static"):
            h = {k: (g.get(f"holdout_{k}_mean"), g.get(f"holdout_{k}_sem"))
                 for k in ("tuned_rmse", "change_pct", "tuned_vs_static_pct")}
            lines.append(f"{'  holdout seeds':{w}s} {'':5s} {_rmse(*h['tuned_rmse']):>22s} "
                         f"{_pct(*h['change_pct']):>17s} {_pct(*h['tuned_vs_static_pct']):>17s}"
                         f" {g['holdout_wins_vs_static']} of {g['holdout_compared_with_static']:<6d}")
    if summary.get("best"):
        b = summary["best"]
        lines += ["", f"best: {b['id']} ({b['metric']} = {b['value']:+.4g})"]
    failed = [r for r in summary["trials"] if r.get("status") == "error"]
    if failed:
        lines += ["", "failed trials:"] + [f"  {r['id']}: {r.get('error', '?')}" for r in failed]
    return "\n".join(lines)
