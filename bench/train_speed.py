"""`quadgen train --seed N` with the default config, timed: wall time, env-steps/s, updates/s and the
nominal RMSE change of the trained agent vs manual gains.  Writes bench/results/train.json.

    .venv/bin/python bench/train_speed.py [--seed 0] [--out runs/bench_train]

Other scenarios are evaluated on ``--eval-seeds`` seeded flights (default 32) next to the shipped
static optimum of the scenario; ``--init-gains FILE`` warm-starts the actor at a gains file, e.g.

    .venv/bin/python bench/train_speed.py --scenario outdoor --reward squared_error \
        --config configs/td3_warm.toml --init-gains quadgen/data/static_outdoor.toml

``--side-by-side``: the learner's speed, today's loop against the fast one, in one process
(bench/results/train_speed.json):

    .venv/bin/python bench/train_speed.py --side-by-side [--budget-s 60] [--reps 2] [--config FILE] [--compile]

Part 1, the gradient step alone (``step_ms``): one DDPG step on a minibatch of a filled replay ring, for
``learner = "autograd"`` (the step of before: a numpy minibatch copied to tensors, autograd, losses read
every step) and ``"fused"`` (quadgen/rl/fused.py on views of the ring's torch storage), at batch 1024
and 256, critic width 128 and 64, one torch thread and two; with ``--compile`` also torch.compile of
the autograd step (its compile time and step time).

Part 2, `quadgen train --json` on the paper's nominal task for ``--budget-s`` seconds per run (the default
config unless ``--config``, without its reward stop), each run a fresh process, alternating the variants
rep by rep: ``today`` (the code of ``--baseline``, by default commit 0d755b3 where the learner work
started, checked out in a temporary git worktree: the loop the speed-up is claimed against),
``before`` (today's code with learner autograd, overlap_env false, one torch thread), ``after`` (the
config as shipped: the fused learner on two torch threads), ``after_overlap`` (the env step in a worker
thread as well), ``after_1thread`` and ``after_2threads`` (one or two torch threads, whatever the config
says).  Updates/s and env-steps/s per run, their medians and the paired ratios of every variant against
today and against before.
Load average and CPU count are recorded.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _worktree  # noqa: E402
import numpy as np  # noqa: E402
import tomli_w  # noqa: E402
import torch  # noqa: E402
from _results import check_name, write_json  # noqa: E402

from quadgen.deploy.envelope import guard_arrays  # noqa: E402
from quadgen.model import load_params  # noqa: E402
from quadgen.rl import DDPGAgent, ReplayBuffer, load_train_config, train  # noqa: E402
from quadgen.rl.denormals import set_flush_denormal  # noqa: E402
from quadgen.rl.evaluate import evaluate  # noqa: E402
from quadgen.rl.shipped import shipped  # noqa: E402
from quadgen.rl.training_task import (  # noqa: E402
    env_factory,
    greedy_evaluator,
    manual_baseline,
    selection_seeds,
    warm_start_action,
)
from quadgen.sim.learning.env import REWARDS  # noqa: E402

VARIANTS: dict[str, dict[str, Any]] = {
    "before": {"learner": "autograd", "overlap_env": False, "torch_threads": 1},
    "after": {},
    "after_overlap": {"learner": "fused", "overlap_env": True},
    "after_1thread": {"torch_threads": 1},
    "after_2threads": {"torch_threads": 2},
}
#: The variant run from the baseline commit's own code (``--baseline``), not from a switch of today's.
TODAY = "today"
#: The commit the learner work started from: the loop whose rates the speed-up is claimed against.
BASELINE_COMMIT = "0d755b3"
REPO = Path(__file__).resolve().parents[1]


def _ring(obs_dim: int = 12, n: int = 50_000) -> ReplayBuffer:
    rng = np.random.default_rng(1)
    buf = ReplayBuffer(100_000, obs_dim, 5)
    buf.add(rng.normal(size=(n, obs_dim)), rng.uniform(-1, 1, (n, 5)), rng.normal(size=n),
            rng.normal(size=(n, obs_dim)), rng.random(n) < 0.01)
    return buf


def _stepper(agent: DDPGAgent, buf: ReplayBuffer, batch: int, rng: np.random.Generator, compiled: Any = None):
    if compiled is not None:
        def step() -> None:
            b = buf.sample_tensors(batch, rng)
            compiled(b["obs"], b["act"], b["rew"], b["next_obs"], b["done"])
    elif agent.cfg.learner == "autograd":
        def step() -> None:
            agent.update(buf.sample(batch, rng))
    else:
        def step() -> None:
            b = buf.sample_tensors(batch, rng)
            agent.update_tensors(b["obs"], b["act"], b["rew"], b["next_obs"], b["done"])
    return step


def step_times(with_compile: bool, reps: int = 5, n: int = 60) -> list[dict[str, Any]]:
    """Median ms per gradient step of each learner, interleaved rep by rep."""
    rows = []
    buf = _ring()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        set_flush_denormal(True)  # on the intra-op pool's threads too, as training does
        for batch, hidden in ((1024, 128), (256, 128), (256, 64)):
            steps = {}
            for learner in ("autograd", "fused"):
                torch.manual_seed(0)
                cfg = load_train_config(None, {"learner": learner, "batch_size": batch, "critic_hidden": hidden})
                steps[learner] = _stepper(DDPGAgent(cfg, np.zeros(12), np.ones(12)), buf, batch,
                                          np.random.default_rng(0))
            times: dict[str, list[float]] = {k: [] for k in steps}
            for _ in range(reps):
                for name, step in steps.items():
                    for _ in range(5):
                        step()
                    t = time.perf_counter()
                    for _ in range(n):
                        step()
                    times[name].append((time.perf_counter() - t) / n * 1e3)
            row = {"threads": threads, "batch_size": batch, "critic_hidden": hidden,
                   **{f"{k}_ms": statistics.median(v) for k, v in times.items()}, "loadavg": list(os.getloadavg())}
            row["fused_speedup"] = row["autograd_ms"] / row["fused_ms"]
            print(row, flush=True)
            rows.append(row)
    torch.set_num_threads(1)
    if with_compile:
        cfg = load_train_config(None, {"learner": "autograd", "batch_size": 256})
        agent = DDPGAgent(cfg, np.zeros(12), np.ones(12))
        compiled = torch.compile(agent._autograd_update)
        step = _stepper(agent, buf, 256, np.random.default_rng(0), compiled)
        t = time.perf_counter()
        for _ in range(3):
            step()
        compile_s = time.perf_counter() - t
        t = time.perf_counter()
        for _ in range(n):
            step()
        row = {"threads": 1, "batch_size": 256, "critic_hidden": 128, "compiled_autograd_ms":
               (time.perf_counter() - t) / n * 1e3, "compile_s": compile_s, "loadavg": list(os.getloadavg())}
        print(row, flush=True)
        rows.append(row)
    set_flush_denormal(False)
    return rows


def train_run(config: str | None, variant: dict[str, Any], budget: float, tree: Path | None = None) -> dict[str, Any]:
    """`quadgen train --json` (nominal, as a user runs it) for ``budget`` seconds in a fresh process: its rates.

    ``tree``: run the code of that checkout (a baseline worktree) instead of this one.  The run's config
    is ``config`` (or the defaults) with the variant's keys, the budget and no reward stop."""
    out = Path(tempfile.mkdtemp(prefix="quadgen-speed-"))
    load = os.getloadavg()
    try:
        settings = tomllib.loads(Path(config).read_text()) if config else {}
        settings.update({"max_wall_s": float(budget), "reward_margin": 1e12, **variant})
        cfg_file = out / "config.toml"
        cfg_file.write_text(tomli_w.dumps(settings))  # tables (e.g. [randomize]) stay tables
        root = tree if tree is not None else REPO
        env = {**os.environ, "PYTHONPATH": str(root)}
        res = subprocess.run([sys.executable, "-m", "quadgen.cli", "train", "--config", str(cfg_file),
                              "--out", str(out / "run"), "--json", "--no-progress"], cwd=root, env=env,
                             capture_output=True, text=True, check=False, timeout=budget + 600)
        if res.returncode != 0:
            tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or ["(no output)"]
            raise RuntimeError(f"quadgen train failed (exit {res.returncode}): {tail[0]}")
        summary = json.loads(res.stdout.strip().splitlines()[-1])
    finally:
        shutil.rmtree(out, ignore_errors=True)
    wall = summary["wall_s"]
    return {"updates_per_s": summary["updates"] / wall, "env_steps_per_s": summary["env_steps"] / wall,
            "updates": summary["updates"], "env_steps": summary["env_steps"], "wall_s": wall,
            "stop_reason": summary["stop_reason"], "loadavg_before": list(load), "loadavg_after": list(os.getloadavg())}


def side_by_side(args: argparse.Namespace) -> None:
    """Part 1 and part 2 of ``--side-by-side`` (module docstring)."""
    names = [v for v in args.variants.split(",") if v]
    data: dict[str, Any] = {"cpu_count": os.cpu_count(), "loadavg_start": list(os.getloadavg()),
                            "torch": torch.__version__, "config": args.config or "default",
                            "budget_s": args.budget_s, "variants": {n: VARIANTS[n] for n in names},
                            "units": {"step_ms": "ms per gradient step", "updates_per_s": "1/s"}}
    with contextlib.ExitStack() as stack:
        tree = None
        if args.baseline:
            data["baseline_commit"] = _worktree.resolve(args.baseline)
            tree = stack.enter_context(_worktree.checkout(args.baseline))
            names = [TODAY, *names]
            data["variants"][TODAY] = {"commit": data["baseline_commit"]}
        name = args.name or "train_speed.json"
        if not args.no_steps:
            data["step_ms"] = step_times(args.compile)
            write_json(name, data)
        runs: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
        for rep in range(args.reps):
            for variant in names:
                if variant == TODAY:
                    row = train_run(None, {}, args.budget_s, tree)
                else:
                    row = train_run(args.config, VARIANTS[variant], args.budget_s)
                runs[variant].append(row)
                print(f"rep {rep} {variant}: {row['updates_per_s']:.1f} updates/s, {row['env_steps_per_s']:.0f} "
                      f"env-steps/s, load {row['loadavg_after'][0]:.2f}", flush=True)
                data["runs"] = runs
                write_json(name, data)
    data["median_updates_per_s"] = {n: statistics.median(r["updates_per_s"] for r in rows)
                                    for n, rows in runs.items() if rows}
    data["median_env_steps_per_s"] = {n: statistics.median(r["env_steps_per_s"] for r in rows)
                                      for n, rows in runs.items() if rows}
    for ref in ("before", TODAY):
        for variant in (v for v in names if v.startswith("after")):
            if runs.get(ref) and runs.get(variant):
                ratios = [a["updates_per_s"] / b["updates_per_s"]
                          for a, b in zip(runs[variant], runs[ref], strict=True)]
                data[f"{variant}_over_{ref}_per_rep"] = ratios
                data[f"{variant}_over_{ref}_median"] = statistics.median(ratios)
    data["loadavg_end"] = list(os.getloadavg())
    print({k: data.get(k) for k in ("median_updates_per_s", "after_over_before_median", f"after_over_{TODAY}_median",
                                    "loadavg_end")})
    print(f"wrote {write_json(name, data)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenario", default="nominal")
    parser.add_argument("--config", default=None)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--name", default=None, help="results file name (default train.json)")
    parser.add_argument("--reward", default="eq26", choices=list(REWARDS))
    parser.add_argument("--init-gains", default=None, help="warm start: a gains TOML the actor starts from")
    parser.add_argument("--eval-seeds", type=int, default=32, help="evaluation flights off nominal (seeds 0, 1, ...)")
    parser.add_argument("--select-seeds", type=int, default=None,
                        help="greedy flights (seeds 10000, ...) choosing best.pt (default 1 nominal, 3 else)")
    parser.add_argument("--keep-all", action="store_true",
                        help="keep every checkpoint in --out (for bench/checkpoint_sweep.py; same training)")
    parser.add_argument("--side-by-side", action="store_true",
                        help="the learner's speed: the loop of before against the fast one (train_speed.json)")
    parser.add_argument("--budget-s", type=float, default=60.0, help="--side-by-side: training seconds per run")
    parser.add_argument("--reps", type=int, default=2, help="--side-by-side: rounds of the variants")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="--side-by-side: loop variants to run")
    parser.add_argument("--compile", action="store_true", help="--side-by-side: also time torch.compile's step")
    parser.add_argument("--no-steps", action="store_true", help="--side-by-side: skip timing the step alone")
    parser.add_argument("--baseline", default=BASELINE_COMMIT, metavar="REV",
                        help="--side-by-side: also run `quadgen train` of this commit's code (variant 'today'); "
                             "'' to skip")
    args = parser.parse_args()
    if args.side_by_side:
        bad = [v for v in args.variants.split(",") if v and v not in VARIANTS]
        if bad:
            parser.error(f"--variants: unknown {bad}; valid: {', '.join(VARIANTS)}")
        if args.name is not None:
            try:
                check_name(args.name)
            except ValueError as exc:
                parser.error(f"--name: {exc}")
        if args.baseline:
            try:
                _worktree.resolve(args.baseline)
            except ValueError as exc:
                parser.error(f"--baseline: {exc}")
        side_by_side(args)
        return
    if args.name is not None:
        try:
            check_name(args.name)  # before ten minutes of training, not after
        except ValueError as exc:
            parser.error(f"--name: {exc}")
    params = load_params()
    overrides: dict = {"seed": args.seed, **({"keep_checkpoints": 0} if args.keep_all else {})}
    if args.init_gains:
        overrides["initial_action"] = warm_start_action(args.init_gains, params)
    cfg = load_train_config(args.config, overrides)
    out = args.out or Path(tempfile.mkdtemp(prefix="quadgen-train-"))
    baseline, _ = manual_baseline(params, args.scenario, min(cfg.num_envs, 4), cfg.seed, args.reward,
                                  cfg.initial_action)
    t0 = time.perf_counter()
    eval_seeds = selection_seeds(args.scenario, args.select_seeds)
    res = train(env_factory(params, args.scenario, args.reward, cfg), cfg, out,
                baseline_reward=baseline, progress=False,
                evaluator=greedy_evaluator(params, args.scenario, eval_seeds))
    wall = time.perf_counter() - t0
    agent = res.best_checkpoint or res.checkpoint
    # evaluation seeds differ from the training and selection seeds
    ev = evaluate(agent, args.scenario, seeds=[0] if args.scenario == "nominal" else list(range(args.eval_seeds)),
                  static_gains=shipped(f"static_{args.scenario}.toml"), params=params,
                  guard=guard_arrays(agent))
    row = {"wall_s": wall, "train_wall_s": res.wall_s, "env_steps_per_s": res.env_steps / res.wall_s,
           "updates_per_s": res.updates / res.wall_s, "change_pct": ev["change_pct"], "seed": args.seed,
           "scenario": args.scenario, "episodes": res.episodes, "env_steps": res.env_steps,
           "updates": res.updates, "stop_reason": res.stop_reason, "manual_rmse": ev["manual_rmse"],
           "tuned_rmse": ev["tuned_rmse"], "checkpoint": agent.name, "algorithm": cfg.algorithm,
           "reward": args.reward, "init_gains": args.init_gains, "eval_seeds": ev["seeds"],
           "static_rmse": ev.get("static_rmse"), "static_change_pct": ev.get("static_change_pct"),
           "select_seeds": eval_seeds, "config": args.config,
           "tuned_vs_static_pct": ev.get("tuned_vs_static_pct"),
           **{k: ev[k] for k in ("tuned_vs_static_mean_pct", "tuned_vs_static_sem_pct", "tuned_vs_static_wins")
              if k in ev}}
    print({k: row[k] for k in ("wall_s", "env_steps_per_s", "updates_per_s", "change_pct", "static_change_pct",
                               "seed", "stop_reason")})
    name = args.name or ("train.json" if args.scenario == "nominal" else f"train_{args.scenario}.json")
    print(f"wrote {write_json(name, row)}")


if __name__ == "__main__":
    main()
