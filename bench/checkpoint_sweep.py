"""Every checkpoint of a training run against the static optimum: how the policy moves over the run.

``best.pt`` is one point of a run.  This flies the greedy actor of every numbered checkpoint (a run
trained with ``keep_checkpoints = 0`` keeps them all) on ``--eval-seeds`` evaluation flights, all
checkpoints in one batched flight, paired seed by seed with the shipped static optimum of the scenario,
and names the checkpoint that ``best.pt`` is (``--only-best``: that one alone, e.g. on further seeds;
``--first-seed 10000 --eval-seeds 16``: the selection flights of ``quadgen train``, to replay the choice
of best.pt offline).  Writes bench/results/<--name>; its "config" holds the run's settings that matter
here (null: the run predates the key, i.e. its default, 0).

    .venv/bin/python bench/checkpoint_sweep.py runs/outdoor --name sweep_outdoor.json [--scenario outdoor]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import check_name, write_json  # noqa: E402

from quadgen.model import load_params  # noqa: E402
from quadgen.rl import load_checkpoint  # noqa: E402
from quadgen.rl.checkpoint import BEST, actor_from_checkpoint  # noqa: E402
from quadgen.rl.evaluate import paired_change  # noqa: E402
from quadgen.rl.shipped import shipped  # noqa: E402
from quadgen.sim.conditions.gains_file import load_gains  # noqa: E402
from quadgen.sim.engine.runner import fly  # noqa: E402
from quadgen.sim.learning.env import make_flight  # noqa: E402
from quadgen.sim.scoring.metrics import rmse  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a quadgen train output folder")
    parser.add_argument("--name", required=True, help="results file name in bench/results")
    parser.add_argument("--scenario", default="outdoor", help="the scenario the run was trained on")
    parser.add_argument("--only-best", action="store_true", help="fly best.pt only (e.g. on further seeds)")
    parser.add_argument("--eval-seeds", type=int, default=32, help="evaluation flights")
    parser.add_argument("--first-seed", type=int, default=0,
                        help="their first seed (0; 10000 replays the selection flights of quadgen train)")
    args = parser.parse_args()
    try:
        check_name(args.name)
    except ValueError as exc:
        parser.error(f"--name: {exc}")
    paths = sorted(args.run.glob("ckpt_*.pt"))
    if not paths:
        parser.error(f"no ckpt_*.pt in {args.run}")
    best = args.run / BEST
    best_ino = best.stat().st_ino if best.is_file() else None
    if best_ino is not None and all(p.stat().st_ino != best_ino for p in paths):
        paths.append(best)  # best.pt links a file since replaced (the final checkpoint of the same episode)
    if args.only_best:
        if best_ino is None:
            parser.error(f"no best.pt in {args.run}")
        paths = [p for p in paths if p.stat().st_ino == best_ino][:1]
    scenario = args.scenario
    data = [load_checkpoint(p) for p in paths]
    params = load_params()
    static_file = shipped(f"static_{scenario}.toml")
    if static_file is None:
        raise SystemExit(f"no shipped static optimum for '{scenario}'")
    seeds = list(range(args.first_seed, args.first_seed + args.eval_seeds))
    t0 = time.perf_counter()
    static = rmse(fly(make_flight(params, scenario, "paper", len(seeds), "c"), seeds,
                      gains=load_gains(static_file, params)).agent_err.T)
    actors = [actor_from_checkpoint(d, p) for d, p in zip(data, paths, strict=True)]
    m, k = len(actors), len(seeds)

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(m, k, -1)
        return torch.cat([actor(o[j]) for j, actor in enumerate(actors)]).numpy().astype(float)

    tuned = rmse(fly(make_flight(params, scenario, "paper", m * k, "c"), seeds * m, policy=policy).agent_err.T)
    tuned = tuned.reshape(m, k)
    rows = []
    for path, ckpt, values in zip(paths, data, tuned, strict=True):
        row = {"checkpoint": path.name, "episodes": int(ckpt["loop"]["episodes"]),
               "env_steps": int(ckpt["loop"]["env_steps"]), "is_best": path.stat().st_ino == best_ino,
               "rmse": float(values.mean()), "per_seed_rmse": values.tolist(),
               "vs_static_pct": float((values.mean() / static.mean() - 1.0) * 100.0),
               **paired_change(values, static, "vs_static")}
        rows.append(row)
        mark = "  <- best.pt" if row["is_best"] else ""
        print(f"{path.name}: {row['vs_static_pct']:+.3f} % (per seed {row['vs_static_mean_pct']:+.3f} "
              f"+- {row['vs_static_sem_pct']:.3f} %, better on {row['vs_static_wins']} of {k}){mark}")
    config = data[0]["config"]
    out = {"scenario": scenario, "eval_seeds": seeds, "static_rmse": float(static.mean()),
           "static_per_seed_rmse": static.tolist(),
           "config": {key: config.get(key) for key in ("algorithm", "seed", "actor_lr", "gamma", "actor_warmup",
                                                      "actor_anchor", "select_confidence", "ou_sigma")},
           "checkpoints": rows, "wall_s": time.perf_counter() - t0}
    print(f"wrote {write_json(args.name, out)}")


if __name__ == "__main__":
    main()
