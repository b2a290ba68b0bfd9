"""Time to a good agent: the greedy agent's RMSE change over the wall time of `quadgen train`, per config
and training seed, and the wall time at which it first comes within 1 point of the static optimum and
stays there.  Writes bench/results/time_to_quality.json (and .png with --plot).

    .venv/bin/python bench/time_to_quality.py --configs default,configs/fast.toml:paired_squared_error \
        --seeds 0,1,2 --budget default=600 --plot

A config is ``default`` (quadgen/data/default_train.toml) or a TOML file, with ``:REWARD`` for a training
reward other than eq 26.  Each run is `quadgen train --config CONFIG --reward REWARD --seed SEED` as the
command runs it (C
backend, manual-gain baseline, greedy selection flights for best.pt, checkpoints), with the actor's
weights copied every ``--snapshot-every-s`` seconds of wall time.  After the run the snapshots fly
offline, all in one batched flight
(quadgen/rl/batched_eval.py), on the evaluation seeds (0 .. K-1, disjoint from the training and
selection seeds), next to the manual gains and the shipped static optimum of the scenario
(quadgen/data/static_<scenario>.toml) on the same seeds.  The raw policy flies (no run-time guard).

"Within 1 point": ``change_vs_manual_pct <= static_change_vs_manual_pct + 1`` (percentage points of the
paper's metric, the RMSE change against the manual gains).  ``time_to_within_1pt_s`` is the first
snapshot from which every later snapshot of the run satisfies it (null if none does).  Wall times count
from the start of the run (baseline flights and setup included).  Runs interleave the configs seed by
seed, so load from other work falls on all of them alike; the load average and CPU count are recorded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import RESULTS_DIR, check_name, write_json  # noqa: E402

from quadgen.model import load_params  # noqa: E402
from quadgen.rl import load_actor, load_train_config, train  # noqa: E402
from quadgen.rl.batched_eval import fixed_gains_rmse, greedy_rmse  # noqa: E402
from quadgen.rl.shipped import shipped_static  # noqa: E402
from quadgen.rl.training_task import (  # noqa: E402
    env_factory,
    greedy_evaluator,
    manual_baseline,
    selection_seeds,
    warm_start_action,
)
from quadgen.sim.conditions.gains_file import load_gains  # noqa: E402
from quadgen.sim.learning.env import REWARDS  # noqa: E402

#: Percentage points of change vs manual within which an agent counts as "as good as static".
WITHIN_PT = 1.0


def _change(value: float, reference: float) -> float:
    return (value / reference - 1.0) * 100.0


def time_within(curve: list[list[float]], static_change: float, within: float = WITHIN_PT) -> float | None:
    """First wall time from which every later point has ``change_vs_manual <= static_change + within``."""
    t_ok = None
    for wall, change, _ in curve:
        if math.isfinite(change) and change <= static_change + within:
            if t_ok is None:
                t_ok = wall
        else:
            t_ok = None
    return t_ok


def _delivered(path: Path, seen: list[tuple[int, dict]]) -> int:
    """Index in ``seen`` of the best.pt at ``path`` now (read when it changed since the last call); -1 if none."""
    try:
        stamp = path.stat().st_mtime_ns
    except FileNotFoundError:
        return len(seen) - 1
    if not seen or seen[-1][0] != stamp:
        seen.append((stamp, load_actor(path).export_arrays()))
    return len(seen) - 1


def parse_config(entry: str) -> tuple[Path | None, str]:
    """``default`` or ``PATH``, optionally ``:REWARD`` -> (config file or None, reward); ValueError if bad."""
    path, _, reward = entry.partition(":")
    reward = reward or "eq26"
    if reward not in REWARDS:
        raise ValueError(f"config {entry}: unknown reward {reward!r}; valid: {', '.join(REWARDS)}")
    if path == "default":
        return None, reward
    if not Path(path).is_file():
        raise ValueError(f"config {entry}: no such file {path}")
    load_train_config(Path(path))
    return Path(path), reward


def run_one(config: str, seed: int, budget: float | None, args: argparse.Namespace, params: Any,
            reference: dict[str, Any]) -> dict[str, Any]:
    """One `quadgen train` run with snapshots, then its offline learning curve."""
    overrides: dict[str, Any] = {"seed": seed}
    if budget is not None:
        overrides["max_wall_s"] = budget
    init_gains = args.init_gains_by_config.get(config)
    if init_gains is not None:  # a warm start, as `quadgen train --init-gains FILE`
        overrides["initial_action"] = warm_start_action(init_gains, params)
    path, reward = parse_config(config)
    cfg = load_train_config(path, overrides)
    out = Path(tempfile.mkdtemp(prefix="quadgen-ttq-"))
    snaps: list[tuple[float, dict]] = []
    counts: list[dict[str, int]] = []
    load_before = os.getloadavg()
    t0 = time.perf_counter()

    best_seen: list[tuple[int, dict]] = []  # (mtime_ns, arrays) of each best.pt the run published
    best_at: list[int] = []  # per snapshot: index into best_seen of the best.pt at that time (-1: none yet)

    def snapshot(_wall: float, actor: Any, count: dict[str, int]) -> None:
        snaps.append((time.perf_counter() - t0, actor.export_arrays()))
        counts.append(count)
        best_at.append(_delivered(out / "run" / "best.pt", best_seen))

    try:
        baseline, _ = manual_baseline(params, args.scenario, min(cfg.num_envs, 4), cfg.seed, reward,
                                      cfg.initial_action)
        res = train(env_factory(params, args.scenario, reward, cfg), cfg, out / "run", baseline_reward=baseline,
                    progress=False, evaluator=greedy_evaluator(params, args.scenario,
                                                               selection_seeds(args.scenario)),
                    snapshot=snapshot, snapshot_every_s=args.snapshot_every_s)
        wall = time.perf_counter() - t0
        snaps.append((wall, res.actor.export_arrays()))  # the actor at the end of the run
        counts.append({"updates": res.updates, "env_steps": res.env_steps, "episodes": res.episodes})
        best_at.append(_delivered(out / "run" / "best.pt", best_seen))
        best = best_seen[best_at[-1]][1] if best_at[-1] >= 0 else None
    finally:
        shutil.rmtree(out, ignore_errors=True)
    load_after = os.getloadavg()
    kind = getattr(cfg, "observation", None)
    t_eval = time.perf_counter()
    actors = [a for _, a in snaps] + [a for _, a in best_seen]
    rmse = greedy_rmse(actors, params, args.scenario, reference["eval_seeds"], observation=kind).mean(axis=1)
    eval_s = time.perf_counter() - t_eval
    manual, static = reference["manual_rmse"], reference["static_rmse"]
    curve = [[round(w, 3), _change(r, manual), _change(r, static)] for (w, _), r in zip(snaps, rmse, strict=False)]
    best_rmse = rmse[len(snaps):]
    # What the run hands over at each snapshot: its best.pt then (before the first one: the untrained actor).
    delivered = [[c[0], *(curve[0][1:] if i < 0 else [_change(best_rmse[i], manual), _change(best_rmse[i], static)])]
                 for c, i in zip(curve, best_at, strict=True)]
    row = {"config": config, "seed": seed, "reward": reward, "budget_s": cfg.max_wall_s, "curve": curve,
           "init_gains": Path(init_gains).name if init_gains else None,
           "time_to_within_1pt_s": time_within(curve, reference["static_change_vs_manual_pct"]),
           "final_change_vs_manual_pct": curve[-1][1], "final_change_vs_static_pct": curve[-1][2],
           "best_pt_change_vs_manual_pct": _change(best_rmse[-1], manual) if best is not None else None,
           "best_pt_curve": delivered,
           "best_pt_time_to_within_1pt_s": time_within(delivered, reference["static_change_vs_manual_pct"]),
           "best_pt_updates": len(best_seen),
           "wall_s": wall, "train_wall_s": res.wall_s, "stop_reason": res.stop_reason, "episodes": res.episodes,
           "env_steps": res.env_steps, "updates": res.updates, "updates_per_s": res.updates / res.wall_s,
           "env_steps_per_s": res.env_steps / res.wall_s, "snapshots": len(snaps), "offline_eval_s": eval_s,
           "curve_updates": [c["updates"] for c in counts], "curve_env_steps": [c["env_steps"] for c in counts],
           "loadavg_before": list(load_before), "loadavg_after": list(load_after),
           "learner": cfg.learner, "overlap_env": cfg.overlap_env, "num_envs": cfg.num_envs,
           "batch_size": cfg.batch_size, "updates_per_step": cfg.updates_per_step, "critic_hidden": cfg.critic_hidden,
           "tau": cfg.tau}
    print(f"{config} seed {seed}: {res.updates / res.wall_s:.0f} updates/s, final {curve[-1][1]:+.2f} % vs manual "
          f"({curve[-1][2]:+.2f} % vs static), within 1 pt from {row['time_to_within_1pt_s']} s; "
          f"load {load_after[0]:.2f}", flush=True)
    return row


def _median(times: list[float | None]) -> float | None:
    """Median with a run that never got there counted as infinitely late (None if the median is one)."""
    ordered = sorted(math.inf if t is None else t for t in times)
    if not ordered:
        return None
    mid = len(ordered) // 2
    value = ordered[mid] if len(ordered) % 2 else (ordered[mid - 1] + ordered[mid]) / 2
    return None if math.isinf(value) else value


def summary(runs: list[dict[str, Any]], configs: list[str]) -> dict[str, Any]:
    """Per config: the times to within 1 pt, how many runs got there, the median over the runs (a run that
    never got there counts as later than any, so the median exists when most runs got there) and a lower
    bound of the median counting those runs at their budget."""
    out: dict[str, Any] = {}
    for config in configs:
        rows = [r for r in runs if r["config"] == config]
        times = [r["time_to_within_1pt_s"] for r in rows]
        bounded = [t if t is not None else r["budget_s"] for t, r in zip(times, rows, strict=True)]
        out[config] = {"times_s": times, "reached": sum(t is not None for t in times), "runs": len(times),
                       "median_s": _median(times),
                       "median_at_least_s": statistics.median(bounded) if bounded else None,
                       "budgets_s": [r["budget_s"] for r in rows]}
        delivered = [r.get("best_pt_time_to_within_1pt_s") for r in rows]
        out[config].update({"best_pt_times_s": delivered, "best_pt_reached": sum(t is not None for t in delivered),
                            "best_pt_median_s": _median(delivered)})
    return out


def speedups(runs: list[dict[str, Any]], configs: list[str]) -> dict[str, Any]:
    """How many times sooner than the first config each other one gets within 1 point, medians over the
    seeds: ``median_ratio`` where both medians exist, else ``median_ratio_at_least`` (the first config's
    median bounded below by counting its runs that never got there at their budget)."""
    s = summary(runs, configs)
    first = s[configs[0]]
    out: dict[str, Any] = {}
    for config in configs[1:]:
        other = s[config]
        row: dict[str, Any] = {"median_ratio": None, "median_ratio_at_least": None}
        if other["median_s"]:
            if first["median_s"] is not None:
                row["median_ratio"] = first["median_s"] / other["median_s"]
            else:
                row["median_ratio_at_least"] = first["median_at_least_s"] / other["median_s"]
        out[config] = row
    return out


def plot(data: dict[str, Any], path: Path) -> Path:
    """Change vs manual over wall time (log axis), one line per run: the raw actor (left) and what the run
    hands over, its best.pt then (right); the static optimum and its +1 pt band."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from quadgen.io.atomic import write_bytes

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    configs = list(dict.fromkeys(r["config"] for r in data["runs"]))
    static = data["static_change_vs_manual_pct"]
    panels = (("curve", "time_to_within_1pt_s", "the raw actor"),
              ("best_pt_curve", "best_pt_time_to_within_1pt_s", "what the run hands over (its best.pt then)"))
    for ax, (key, t_key, title) in zip(axes, panels, strict=True):
        labelled: set[str] = set()
        for run in data["runs"]:
            if key not in run:
                continue
            c = colours[configs.index(run["config"]) % len(colours)]
            label = None if run["config"] in labelled else run["config"]
            labelled.add(run["config"])
            ax.plot([p[0] for p in run[key]], [p[1] for p in run[key]], color=c, lw=1.2, alpha=0.85, label=label)
            if run.get(t_key) is not None:
                ax.axvline(run[t_key], color=c, lw=0.6, ls=":")
        ax.axhline(static, color="k", lw=1.0, label=f"static optimum ({static:+.1f} %)")
        ax.axhline(static + WITHIN_PT, color="k", lw=0.8, ls="--", label=f"static + {WITHIN_PT:g} point")
        ax.set_xscale("log")
        ax.set_xlabel("wall time of quadgen train (s, log scale)")
        ax.set_ylim(static - 2, 5)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(title, fontsize=9)
    axes[0].set_ylabel("RMSE change vs manual gains (%)")
    axes[1].legend(loc="upper right", fontsize=7)
    fig.suptitle(f"Time to a good agent, scenario '{data['scenario']}', {len(data['runs'])} runs "
                 f"({data['cpu_count']} CPUs, load {data['loadavg_end'][0]:.1f} at the end)", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return write_bytes(path, buf.getvalue())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", default="default,configs/fast.toml:paired_squared_error",
                        help="comma-separated training configs: 'default' (quadgen/data/default_train.toml) or a "
                             f"TOML file, each optionally ':REWARD' ({', '.join(REWARDS)}; default eq26)")
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    parser.add_argument("--budget", action="append", default=[], metavar="CONFIG=S",
                        help="max_wall_s of a config's runs (default: the config's own); repeatable")
    parser.add_argument("--init-gains", action="append", default=[], metavar="CONFIG=FILE",
                        help="warm start a config's runs at a gains TOML (as quadgen train --init-gains); repeatable")
    parser.add_argument("--scenario", default="nominal")
    parser.add_argument("--eval-seeds", type=int, default=1,
                        help="evaluation flights per snapshot, seeds 0..K-1 (nominal has no random part: 1)")
    parser.add_argument("--snapshot-every-s", type=float, default=5.0)
    parser.add_argument("--name", default="time_to_quality.json", help="results file in bench/results")
    parser.add_argument("--plot", action="store_true", help="also write the figure (same name, .png)")
    parser.add_argument("--plot-only", action="store_true",
                        help="no runs: draw the figure of the existing results file --name")
    args = parser.parse_args()
    if args.plot_only:
        try:
            check_name(args.name)
            data = json.loads((RESULTS_DIR / args.name).read_text())
        except (ValueError, OSError) as exc:
            parser.error(f"--plot-only: {exc}")
        print(f"wrote {plot(data, RESULTS_DIR / (Path(args.name).stem + '.png'))}")
        return
    try:
        check_name(args.name)
        configs = [c.strip() for c in args.configs.split(",") if c.strip()]
        seeds = [int(s) for s in args.seeds.split(",")]
        budgets = {k: float(v) for k, v in (b.split("=", 1) for b in args.budget)}
        for c in configs:
            parse_config(c)
        unknown = set(budgets) - set(configs)
        if unknown:
            raise ValueError(f"--budget for configs not run: {', '.join(sorted(unknown))}")
        args.init_gains_by_config = {k: v for k, v in (b.split("=", 1) for b in args.init_gains)}
        unknown = set(args.init_gains_by_config) - set(configs)
        if unknown:
            raise ValueError(f"--init-gains for configs not run: {', '.join(sorted(unknown))}")
        for gains_file in args.init_gains_by_config.values():
            if not Path(gains_file).is_file():
                raise ValueError(f"--init-gains: no such file {gains_file}")
    except (ValueError, OSError) as exc:
        parser.error(str(exc))
    params = load_params()
    static_file = shipped_static(args.scenario)
    if static_file is None:
        parser.error(f"no static optimum shipped for scenario {args.scenario!r}")
    eval_seeds = list(range(args.eval_seeds))
    manual = float(fixed_gains_rmse(params.gains.to_vector(), params, args.scenario, eval_seeds).mean())
    static = float(fixed_gains_rmse(load_gains(static_file, params), params, args.scenario, eval_seeds).mean())
    reference = {"eval_seeds": eval_seeds, "manual_rmse": manual, "static_rmse": static,
                 "static_change_vs_manual_pct": _change(static, manual)}
    data: dict[str, Any] = {"scenario": args.scenario, "static_gains": static_file.name,
                            **reference,
                            "within_pt": WITHIN_PT, "cpu_count": os.cpu_count(), "loadavg_start": list(os.getloadavg()),
                            "snapshot_every_s": args.snapshot_every_s, "units": {"curve": ["s", "%", "%"]},
                            "runs": []}
    for seed in seeds:
        for config in configs:
            data["runs"].append(run_one(config, seed, budgets.get(config), args, params, reference))
            data["loadavg_end"] = list(os.getloadavg())
            data["summary"] = summary(data["runs"], configs)
            write_json(args.name, data)  # after every run: a long measurement keeps what it has
    data["speedup_vs_first"] = speedups(data["runs"], configs)
    write_json(args.name, data)
    print({c: (v["times_s"], v["median_s"]) for c, v in data["summary"].items()}, data["speedup_vs_first"])
    if args.plot:
        print(f"wrote {plot(data, RESULTS_DIR / (Path(args.name).stem + '.png'))}")


if __name__ == "__main__":
    main()
