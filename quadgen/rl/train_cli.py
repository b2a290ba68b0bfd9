"""`quadgen train`: DDPG (or TD3) on the batched gain-tuning environment, paper settings by default."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def warm_start_action(path: str | Path, params) -> list[float]:
    """``initial_action`` of a warm start at the gains file ``path`` (inverse of eq 22; ParamsError if unreachable)."""
    from quadgen.sim.gains_file import action_for_gains, load_gains

    return action_for_gains(load_gains(path, params), params, str(path)).tolist()


def selection_seeds(scenario, count: int | None = None) -> list[int]:
    """Seeds of the greedy flights that choose best.pt: ``count`` of them (default 1 nominal, 3 otherwise)."""
    from quadgen.sim.scenarios import get_scenario

    scen = get_scenario(scenario) if isinstance(scenario, str) else scenario
    n = count if count is not None else (1 if scen.is_nominal else 3)
    if n < 1:
        raise ValueError("at least one selection flight is needed")
    return [10_000 + i for i in range(n)]


def env_factory(params, scenario: str, reward: str, cfg):
    """``n -> GainTuningVecEnv`` on the C backend; the paired reward's reference is the warm start (else manual)."""
    from quadgen.sim.env import GainTuningVecEnv

    def factory(n: int) -> GainTuningVecEnv:
        return GainTuningVecEnv(num_envs=n, scenario=scenario, params=params, backend="c", reward=reward,
                                reference_action=cfg.initial_action or None)

    return factory


def manual_baseline(params, scenario: str, num_envs: int, seed: int, reward: str = "eq26",
                    reference_action: Sequence[float] | None = None) -> tuple[float, float]:
    """Mean episode reward (of the env's ``reward``) and RMSE of the manual gains over seeded flights.

    ``reference_action``: the reference vehicles' fixed action of the paired reward (default 0, manual).
    """
    from quadgen.analysis.metrics import rmse
    from quadgen.model import layout
    from quadgen.sim.env import make_flight, step_reward
    from quadgen.sim.runner import fly

    flight = make_flight(params, scenario, "paper", num_envs, "c")
    seeds = [seed * 1_000_003 + i for i in range(num_envs)]
    log = fly(flight, seeds, gains=params.gains.to_vector())
    ref_err = [None] * len(log.agent_err)
    if reward == "paired_squared_error":
        n_ref = np.zeros(layout.N_TUNED) if not reference_action else np.asarray(reference_action, dtype=float)
        ref_err = list(fly(flight, seeds, gains=flight.gains_for_action(np.tile(n_ref, (num_envs, 1)))).agent_err)
    rewards = np.array([step_reward(reward, e, flight.backend, r)
                        for e, r in zip(log.agent_err, ref_err, strict=True)])  # (T, N)
    return float(np.mean(rewards.sum(axis=0))), float(np.mean(rmse(log.agent_err.T)))


def greedy_evaluator(params, scenario: str, seeds: Sequence[int]):
    """Scores = minus the RMSE of each greedy flight of the actor (noise-free actions, fixed seeds)."""
    from quadgen.analysis.metrics import rmse
    from quadgen.rl.evaluate import actor_policy
    from quadgen.sim.env import make_flight
    from quadgen.sim.runner import fly

    seeds = list(seeds)
    flight = make_flight(params, scenario, "paper", len(seeds), "c")

    def score(actor) -> np.ndarray:
        was_training = actor.training
        actor.eval()
        try:
            log = fly(flight, seeds, policy=actor_policy(actor))
        finally:
            actor.train(was_training)
        return -np.asarray(rmse(log.agent_err.T), dtype=float)

    return score


def train_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen train`."""
    from quadgen.model.params import load_params
    from quadgen.rl.config import load_train_config
    from quadgen.rl.train import train
    from quadgen.sim.env import REWARDS
    from quadgen.sim.scenarios import get_scenario

    parser = argparse.ArgumentParser(prog="quadgen train", description="Train the gain-tuning agent.")
    parser.add_argument("--config", help="training TOML overriding quadgen/data/default_train.toml")
    parser.add_argument("--scenario", default="nominal")
    parser.add_argument("--params", help="parameter TOML overriding the defaults")
    parser.add_argument("--out", type=Path, default=Path("runs/train"))
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--resume", action="store_true", help="continue exactly from OUT/last.pt")
    parser.add_argument("--device", default=None, help="torch device: cpu or cuda")
    parser.add_argument("--reward", default="eq26", choices=list(REWARDS),
                        help="eq26: the paper's binned reward; squared_error: -100 ||e_eta||^2 per step; "
                             "paired_squared_error: that minus the same of a reference vehicle flying the "
                             "--init-gains (else manual) gains through the same disturbances")
    parser.add_argument("--init-gains", type=Path, default=None,
                        help="warm start: a gains TOML (e.g. from quadgen optimize-gains) the actor starts from")
    parser.add_argument("--eval-seeds", type=int, default=None,
                        help="greedy evaluation flights per checkpoint that choose best.pt (default 1 on nominal, "
                             "3 otherwise; their seeds 10000, 10001, ... are used for nothing else)")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")
    args = parser.parse_args(argv)
    overrides = {k: v for k, v in (("seed", args.seed), ("device", args.device)) if v is not None}
    params = load_params(args.params)
    if args.init_gains is not None:
        overrides["initial_action"] = warm_start_action(args.init_gains, params)
    cfg = load_train_config(args.config, overrides)
    if args.eval_seeds is not None and args.eval_seeds < 1:
        parser.error("--eval-seeds must be at least 1")
    eval_seeds = selection_seeds(get_scenario(args.scenario), args.eval_seeds)
    if args.device and args.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise SystemExit("quadgen train: error: --device cuda asked for, but torch sees no CUDA device")
    baseline, manual_rmse = manual_baseline(params, args.scenario, min(cfg.num_envs, 4), cfg.seed, args.reward,
                                            cfg.initial_action)
    if not args.json:
        print(f"manual-gain baseline on '{args.scenario}': episode reward {baseline:.0f}, "
              f"RMSE {manual_rmse * 1e3:.3f} e-3 rad", file=sys.stderr)

    res = train(env_factory(params, args.scenario, args.reward, cfg), cfg, args.out, baseline_reward=baseline,
                resume=args.resume, progress=not args.no_progress,
                evaluator=greedy_evaluator(params, args.scenario, eval_seeds))
    summary = {"stop_reason": res.stop_reason, "episodes": res.episodes, "env_steps": res.env_steps,
               "updates": res.updates, "wall_s": res.wall_s, "mean_reward": res.mean_reward,
               "baseline_reward": baseline, "manual_rmse": manual_rmse,
               "checkpoint": str(res.checkpoint) if res.checkpoint else None, "scenario": args.scenario,
               "best_checkpoint": str(res.best_checkpoint) if res.best_checkpoint else None,
               "best_rmse": -res.best_score if res.best_checkpoint else None}
    print(json.dumps(summary) if args.json else
          f"stopped ({res.stop_reason}) after {res.episodes} episodes, {res.env_steps} env steps, "
          f"{res.wall_s:.0f} s; mean reward {res.mean_reward:.0f} vs baseline {baseline:.0f}; "
          f"checkpoint {res.checkpoint}; best greedy RMSE {-res.best_score * 1e3:.3f} e-3 rad in "
          f"{res.best_checkpoint}")
    return 0


if __name__ == "__main__":
    sys.exit(train_main(sys.argv[1:]))
