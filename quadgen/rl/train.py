"""The DDPG / TD3 training loop over a batched vector environment (SPEC section 5; CleanRL-style).

Read top to bottom, :func:`train` is: seed -> build env, agent, buffer, noise (or restore them from
``out_dir/last.pt``) -> loop { act with OU noise, step all N envs, store the live transitions, take
``updates_per_step`` gradient steps, log finished episodes, checkpoint, check the stop rules }.

Vector-env conventions (CONTRACTS.md, gymnasium "next-step" autoreset): after a step that returns
``terminated | truncated`` for env i, the next ``step`` ignores env i's action and returns its reset
observation with reward 0.  That transition is not stored.  Truncation (the 900-step time limit) is
stored as non-terminal so the critic bootstraps through it; only ``terminated`` sets ``done``.

Training stops when the mean reward of the last ``reward_window`` episodes exceeds
``baseline_reward + reward_margin`` (the manual-gain episode reward, SPEC section 5), or at a budget.
Ctrl-C finishes the current step, writes a checkpoint and returns; ``resume=True`` then continues
exactly (bitwise, same machine and thread count) when the env offers ``get_state()/set_state()`` and
either the checkpoint lies between episodes of every env (periodic checkpoints of an env whose vehicles
all end together) or the env sets ``state_is_exact = True`` (its state includes running episodes).
Otherwise the resumed run restores what env state there is (e.g. a seed sequence), resets the env
and starts fresh episodes.

Files in ``out_dir``: ``episodes.csv`` (one row per finished episode: episode, env_steps, wall_s,
reward, rmse, critic_loss, actor_loss), TensorBoard events, ``config.toml``, ``ckpt_XXXXXX.pt`` and
``last.pt`` (see :mod:`quadgen.rl.checkpoint`).
"""

from __future__ import annotations

import contextlib
import csv
import math
import random
import signal
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from quadgen.rl.agent import DDPGAgent
from quadgen.rl.checkpoint import (
    BEST,
    LAST,
    CheckpointError,
    checkpoint_name,
    load_checkpoint,
    prune_checkpoints,
    publish_last,
    require,
    save_checkpoint,
)
from quadgen.rl.config import (
    RESUMABLE_FIELDS,
    ConfigError,
    TrainConfig,
    config_differences,
    config_from_dict,
    save_train_config,
)
from quadgen.rl.networks import ACT_DIM, Actor
from quadgen.rl.noise import OUNoise
from quadgen.rl.replay import ReplayBuffer
from quadgen.rl.selection import improves

CSV_NAME = "episodes.csv"
CSV_COLUMNS = ("episode", "env_steps", "wall_s", "reward", "rmse", "critic_loss", "actor_loss")


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    stop_reason: str            # "reward", "max_episodes", "max_env_steps", "max_wall_s" or "interrupted"
    episodes: int
    env_steps: int
    updates: int
    wall_s: float
    mean_reward: float          # over the last reward_window episodes (nan before the first one)
    baseline_reward: float | None
    checkpoint: Path | None     # out_dir/last.pt
    actor: Actor
    best_checkpoint: Path | None = None  # out_dir/best.pt: the checkpoint with the best evaluator score
    best_score: float = -math.inf


@dataclass
class LoopState:
    """Everything of the loop besides agent, buffer and noise that a checkpoint must carry."""

    obs: np.ndarray                 # (N, obs_dim) current observations
    ep_return: np.ndarray           # (N,) reward so far in the running episodes
    ep_len: np.ndarray              # (N,) agent steps so far in the running episodes
    autoreset: np.ndarray           # (N,) True where the next step is the env's autoreset step
    episodes: int = 0
    env_steps: int = 0
    vec_steps: int = 0
    update_credit: float = 0.0      # fractional gradient steps carried over (updates_per_step < 1)
    wall_s: float = 0.0
    last_ckpt_episode: int = 0
    window: list[float] = field(default_factory=list)  # the last reward_window episode rewards
    rmse_window: list[float] = field(default_factory=list)  # their info["rmse"] where the env gives one
    loss_sums: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])  # critic, n, actor, n
    best_score: float = -math.inf   # evaluator score of out_dir/best.pt (mean over its flights)
    best_scores: list[float] = field(default_factory=list)  # its per-flight scores (paired selection)


class _DeferredInterrupt:
    """First Ctrl-C only sets a flag (the loop stops at the end of the step); a second one interrupts."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> _DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


@contextlib.contextmanager
def _flush_denormals() -> Iterator[None]:
    """Flush subnormal floats to zero while training (restored to torch's default afterwards).

    After a few thousand updates some weights, gradients or Adam moments of the networks become
    subnormal, and every operation on them takes the CPU's slow path: measured here, one TD3 update
    on a 10-minute checkpoint took 93 ms instead of 10 ms.  Values below 1.2e-38 change nothing else.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


@contextlib.contextmanager
def _closing(*resources: Any) -> Iterator[None]:
    """Close the progress bar, the logs and the env however the loop ends."""
    try:
        yield
    finally:
        for r in resources:
            if callable(getattr(r, "close", None)):
                r.close()


def _check_env(env: Any, cfg: TrainConfig) -> None:
    n = getattr(env, "num_envs", cfg.num_envs)
    if n != cfg.num_envs:
        raise ValueError(f"env_factory({cfg.num_envs}) built an env with num_envs = {n}")
    mode = getattr(env, "metadata", {}).get("autoreset_mode")
    if mode is not None and getattr(mode, "value", mode) != "NextStep":
        raise ValueError(f"the training loop needs gymnasium next-step autoreset, the env uses {mode!r}")


def _obs_scaling(cfg: TrainConfig, env: Any, obs_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Config scaling if given, else the env's ``obs_mean``/``obs_scale`` attributes, else identity."""
    if cfg.obs_mean:
        mean, scale = np.array(cfg.obs_mean), np.array(cfg.obs_scale)
    elif getattr(env, "obs_mean", None) is not None and getattr(env, "obs_scale", None) is not None:
        mean, scale = np.asarray(env.obs_mean, dtype=float), np.asarray(env.obs_scale, dtype=float)
    else:
        mean, scale = np.zeros(obs_dim), np.ones(obs_dim)
    if mean.shape != (obs_dim,) or scale.shape != (obs_dim,):
        raise ValueError(f"observation scaling shapes {mean.shape}, {scale.shape}; obs has {obs_dim}")
    return mean, scale


def _act_dim(env: Any) -> int:
    space = getattr(env, "single_action_space", None)
    shape = getattr(space, "shape", None)
    return int(shape[0]) if shape else ACT_DIM


def _episode_values(info: dict[str, Any], key: str, done: np.ndarray) -> np.ndarray:
    """``info[key]`` of the envs that finished an episode (gymnasium ``_key`` masks honoured), else nan."""
    out = np.full(int(done.sum()), np.nan)
    if key not in info:
        return out
    values = np.asarray(info[key], dtype=float)
    if values.shape != done.shape:
        return out
    mask = np.asarray(info.get(f"_{key}", np.ones_like(done)), dtype=bool)
    out[:] = np.where(mask[done], values[done], np.nan)
    return out


class _Logs:
    """CSV (one row per finished episode) and TensorBoard scalars in ``out_dir``."""

    def __init__(self, out_dir: Path, resume_episode: int | None, purge_step: int | None) -> None:
        path = out_dir / CSV_NAME
        if resume_episode is not None and path.exists():
            with open(path, newline="") as f:  # drop rows written after the checkpoint we resume from
                rows = [r for r in csv.DictReader(f) if int(r["episode"]) <= resume_episode]
            with open(path, "w", newline="") as f:
                w = csv.DictWriter(f, CSV_COLUMNS)
                w.writeheader()
                w.writerows(rows)
        new = not path.exists()
        # Line-buffered: each episode's row is on disk at once (``tail -f`` shows progress, a crash
        # between checkpoints loses no row), not only at the next checkpoint.
        self._file = open(path, "a", newline="", buffering=1)  # noqa: SIM115 (closed by close())
        self._csv = csv.writer(self._file)
        if new:
            self._csv.writerow(CSV_COLUMNS)
        self.tb = SummaryWriter(log_dir=str(out_dir), purge_step=purge_step)

    def episode(self, row: tuple[Any, ...]) -> None:
        self._csv.writerow(["" if isinstance(v, float) and math.isnan(v) else v for v in row])

    def scalars(self, step: int, values: dict[str, float]) -> None:
        for tag, value in values.items():
            if not math.isnan(value):
                self.tb.add_scalar(tag, value, step)

    def flush(self) -> None:
        self._file.flush()
        self.tb.flush()

    def close(self) -> None:
        self._file.close()
        self.tb.close()


def _payload(cfg: TrainConfig, agent: DDPGAgent, buffer: ReplayBuffer, noise: OUNoise,
             replay_rng: np.random.Generator, loop: LoopState, env: Any, baseline: float | None) -> dict:
    return {
        "config": cfg.to_dict(),
        "obs_dim": buffer.obs_dim,
        "act_dim": buffer.act_dim,
        "agent": agent.state_dict(),
        "replay": buffer.state_dict(),
        "noise": noise.state_dict(),
        "rng": {
            "torch": torch.get_rng_state(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            "replay": replay_rng.bit_generator.state,
            "python": random.getstate(),
        },
        "loop": dict(vars(loop)),
        "env_state": env.get_state() if hasattr(env, "get_state") else None,
        "baseline_reward": baseline,
    }


def _restore(path: Path, data: dict, cfg: TrainConfig, agent: DDPGAgent, buffer: ReplayBuffer, noise: OUNoise,
             replay_rng: np.random.Generator, loop: LoopState, env: Any) -> str:
    """Load a checkpoint into freshly built objects.

    Returns "exact" when the env restored its state and either declares it exact (``state_is_exact``)
    or the checkpoint lies between episodes for every env (nothing in flight to lose), "state" when
    it restored a state that may miss the running episodes (e.g. only a seed sequence), else "none".
    """
    require(data, path, "config", "obs_dim", "act_dim", "agent", "replay", "noise", "rng", "loop")
    try:
        # keys newer than the checkpoint take their shipped defaults (each default is the old behaviour)
        saved = config_from_dict(data["config"], source="checkpoint config")
    except ValueError as exc:
        raise CheckpointError(path, str(exc)) from exc
    diff = config_differences(saved, cfg, ignore=RESUMABLE_FIELDS)
    if diff:
        text = ", ".join(f"{k}: {a!r} in the checkpoint, {b!r} now" for k, (a, b) in diff.items())
        raise CheckpointError(path, f"configuration differs from the checkpoint's ({text})")
    if (data["obs_dim"], data["act_dim"]) != (buffer.obs_dim, buffer.act_dim):
        raise CheckpointError(path, f"written for obs/act dims {data['obs_dim']}/{data['act_dim']}, "
                                    f"the env has {buffer.obs_dim}/{buffer.act_dim}")
    try:
        agent.load_state_dict(data["agent"])
        buffer.load_state_dict(data["replay"])
        noise.load_state_dict(data["noise"])
        rng = data["rng"]
        torch.set_rng_state(rng["torch"])
        if rng.get("cuda") is not None and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(rng["cuda"])
        replay_rng.bit_generator.state = rng["replay"]
        random.setstate(rng["python"])
        state = dict(data["loop"])
        for name in ("obs", "ep_return", "ep_len", "autoreset"):
            arr = np.asarray(state[name])
            if arr.shape[:1] != (cfg.num_envs,):
                raise ValueError(f"loop state '{name}' has shape {arr.shape} for {cfg.num_envs} envs")
        vars(loop).update(state)
    except (KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise CheckpointError(path, f"does not fit this run: {type(exc).__name__}: {exc}") from exc
    if data.get("env_state") is None or not hasattr(env, "set_state"):
        return "none"
    env.set_state(data["env_state"])
    return "exact" if getattr(env, "state_is_exact", False) or bool(np.all(loop.autoreset)) else "state"


def train(
    env_factory: Callable[[int], Any],
    cfg: TrainConfig,
    out_dir: str | Path,
    baseline_reward: float | None = None,
    resume: bool = False,
    progress: bool = True,
    evaluator: Callable[[Actor], float] | None = None,
) -> TrainResult:
    """Train a DDPG/TD3 agent on ``env_factory(cfg.num_envs)``; write logs and checkpoints to ``out_dir``.

    ``baseline_reward``: the manual-gain episode reward; None disables the reward stop rule.
    ``resume``: continue from ``out_dir/last.pt`` (budget, stop and checkpoint fields of ``cfg`` may
    differ from the checkpoint's, nothing else).
    ``evaluator``: scores the deterministic actor (higher is better, e.g. minus the RMSE of a greedy
    flight; a number, or one number per flight) at every checkpoint; the best-scoring checkpoint is
    kept as ``out_dir/best.pt`` (the agent a user ships, as MATLAB's SaveAgentCriteria would). With
    ``cfg.select_confidence > 0`` the untrained actor is checkpointed and scored first, and a later
    checkpoint replaces best.pt only when it is better by that many paired standard errors
    (:func:`quadgen.rl.selection.improves`). It must not touch the training RNGs.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.torch_threads)
    random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    noise_seed, replay_seed = np.random.SeedSequence(cfg.seed).spawn(2)
    replay_rng = np.random.default_rng(replay_seed)

    env = env_factory(cfg.num_envs)
    _check_env(env, cfg)
    obs, _ = env.reset(seed=cfg.seed)
    obs = np.asarray(obs)
    n_envs, obs_dim = obs.shape
    act_dim = _act_dim(env)
    if cfg.initial_action and len(cfg.initial_action) != act_dim:
        raise ConfigError(f"'initial_action' has {len(cfg.initial_action)} entries; the environment's actions "
                          f"have {act_dim}")
    obs_mean, obs_scale = _obs_scaling(cfg, env, obs_dim)
    agent = DDPGAgent(cfg, obs_mean, obs_scale, act_dim)
    buffer = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim)
    noise = OUNoise(n_envs, act_dim, np.random.default_rng(noise_seed), theta=cfg.ou_theta,
                    sigma=cfg.ou_sigma, Ts=cfg.Ts, mu=cfg.ou_mu, sigma_decay=cfg.ou_sigma_decay,
                    sigma_min=cfg.ou_sigma_min)
    loop = LoopState(obs=obs, ep_return=np.zeros(n_envs), ep_len=np.zeros(n_envs, dtype=np.int64),
                     autoreset=np.zeros(n_envs, dtype=bool))

    if resume:
        path = out_dir / LAST
        data = load_checkpoint(path, map_location=agent.device)
        restored = _restore(path, data, cfg, agent, buffer, noise, replay_rng, loop, env)
        if restored != "exact":
            # Start fresh episodes and drop the partial ones: with the env's restored seed sequence
            # where it has one, else with a new seed.
            obs, _ = env.reset(seed=None if restored == "state" else cfg.seed + loop.env_steps + 1)
            loop.obs, loop.autoreset = np.asarray(obs), np.zeros(n_envs, dtype=bool)
            loop.ep_return[:], loop.ep_len[:] = 0.0, 0
            noise.reset()
    save_train_config(cfg, out_dir / "config.toml")

    logs = _Logs(out_dir, loop.episodes if resume else None, loop.env_steps + 1 if resume else None)
    bar = tqdm(total=cfg.max_episodes or None, initial=loop.episodes, unit="ep", disable=not progress,
               dynamic_ncols=True, desc=cfg.algorithm)
    window: deque[float] = deque(loop.window, maxlen=cfg.reward_window)
    rmse_window: deque[float] = deque(loop.rmse_window, maxlen=cfg.reward_window)
    mean_reward = float(np.mean(window)) if window else math.nan
    t_start, wall_before = time.perf_counter(), loop.wall_s
    rate_t, rate_steps, rate_updates = t_start, loop.env_steps, agent.n_updates
    steps_per_s = updates_per_s = math.nan
    stop_reason = ""
    saved_at = -1  # vec_steps of the newest checkpoint written by this call

    def checkpoint() -> Path:
        nonlocal saved_at
        loop.window, loop.rmse_window = list(window), list(rmse_window)
        loop.wall_s = wall_before + time.perf_counter() - t_start
        loop.last_ckpt_episode = loop.episodes
        ckpt = save_checkpoint(out_dir / checkpoint_name(loop.episodes),
                               _payload(cfg, agent, buffer, noise, replay_rng, loop, env, baseline_reward))
        last = publish_last(ckpt, out_dir)
        if evaluator is not None:
            scores = np.atleast_1d(np.asarray(evaluator(agent.actor), dtype=float)).ravel()
            score = float(scores.mean())
            logs.scalars(loop.env_steps, {"eval/score": score})
            if improves(scores, loop.best_scores, loop.best_score, cfg.select_confidence):
                loop.best_score, loop.best_scores = score, scores.tolist()
                publish_last(ckpt, out_dir, name=BEST)
        prune_checkpoints(out_dir, cfg.keep_checkpoints)
        logs.flush()
        saved_at = loop.vec_steps
        return last

    with _DeferredInterrupt() as interrupt, _closing(bar, logs, env), _flush_denormals():
        if evaluator is not None and cfg.select_confidence > 0 and loop.vec_steps == 0:
            checkpoint()  # the untrained (e.g. warm-started) actor is the first incumbent of best.pt
        try:
            while not stop_reason:
                # 1. Act: deterministic policy plus OU exploration noise, clipped to the action bounds.
                actions = np.clip(agent.act(loop.obs) + noise.sample(), -1.0, 1.0)
                next_obs, reward, terminated, truncated, info = env.step(actions)
                next_obs = np.asarray(next_obs)
                terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
                reward = np.asarray(reward, dtype=float)

                # 2. Store the live transitions (not the autoreset ones); only termination ends bootstrapping.
                live = ~loop.autoreset
                if live.all():
                    buffer.add(loop.obs, actions, reward, next_obs, terminated)
                else:
                    buffer.add(loop.obs[live], actions[live], reward[live], next_obs[live], terminated[live])
                loop.ep_return += np.where(live, reward, 0.0)
                loop.ep_len += live
                done = (terminated | truncated) & live
                noise.reset(loop.autoreset)  # envs that just began a new episode restart their noise
                loop.autoreset = done
                loop.obs = next_obs
                loop.env_steps += int(live.sum())
                loop.vec_steps += 1

                # 3. Learn: updates_per_step gradient steps once the buffer holds learning_starts transitions.
                if len(buffer) >= cfg.effective_learning_starts:
                    loop.update_credit += cfg.updates_per_step
                    for _ in range(int(loop.update_credit)):
                        critic_loss, actor_loss = agent.update(buffer.sample(cfg.batch_size, replay_rng))
                        loop.loss_sums[0] += critic_loss
                        loop.loss_sums[1] += 1
                        if actor_loss is not None:
                            loop.loss_sums[2] += actor_loss
                            loop.loss_sums[3] += 1
                    loop.update_credit -= int(loop.update_credit)

                # 4. Bookkeeping of finished episodes: CSV, TensorBoard, progress bar.
                wall = wall_before + time.perf_counter() - t_start
                if done.any():
                    rewards, rmses = loop.ep_return[done], _episode_values(info, "rmse", done)
                    s = loop.loss_sums
                    c_loss = s[0] / s[1] if s[1] else math.nan
                    a_loss = s[2] / s[3] if s[3] else math.nan
                    loop.loss_sums = [0.0, 0.0, 0.0, 0.0]
                    for r, e in zip(rewards.tolist(), rmses.tolist(), strict=True):
                        loop.episodes += 1
                        window.append(r)
                        if math.isfinite(e):
                            rmse_window.append(e)
                        logs.episode((loop.episodes, loop.env_steps, round(wall, 3), r, e, c_loss, a_loss))
                    lengths = loop.ep_len[done]
                    loop.ep_return[done], loop.ep_len[done] = 0.0, 0
                    mean_reward = float(np.mean(window))
                    mean_rmse = float(np.mean(rmse_window)) if rmse_window else math.nan
                    now = time.perf_counter()
                    if now > rate_t:
                        steps_per_s = (loop.env_steps - rate_steps) / (now - rate_t)
                        updates_per_s = (agent.n_updates - rate_updates) / (now - rate_t)
                        rate_t, rate_steps, rate_updates = now, loop.env_steps, agent.n_updates
                    logs.scalars(loop.env_steps, {
                        "episode/reward": float(rewards.mean()), "episode/mean_reward": mean_reward,
                        "episode/rmse": float(np.nanmean(rmses)) if np.isfinite(rmses).any() else math.nan,
                        "episode/length": float(lengths.mean()), "episode/count": float(loop.episodes),
                        "loss/critic": c_loss, "loss/actor": a_loss, "noise/sigma": noise.sigma,
                        "perf/env_steps_per_s": steps_per_s, "perf/updates_per_s": updates_per_s,
                    })
                    bar.update(int(done.sum()))
                    base = f" (baseline {baseline_reward:.1f})" if baseline_reward is not None else ""
                    rmse = f" rmse {mean_rmse:.3g}" if rmse_window else ""
                    bar.set_postfix_str(f"R {mean_reward:.1f}{base}{rmse} {steps_per_s:.0f} steps/s",
                                        refresh=False)
                    if cfg.checkpoint_every and loop.episodes // cfg.checkpoint_every > (
                            loop.last_ckpt_episode // cfg.checkpoint_every):
                        try:
                            checkpoint()
                        except CheckpointError as exc:
                            warnings.warn(f"periodic checkpoint failed, training goes on: {exc}",
                                          stacklevel=1)

                # 5. Stop rules.
                if (baseline_reward is not None and len(window) >= cfg.reward_window
                        and mean_reward > baseline_reward + cfg.reward_margin):
                    stop_reason = "reward"
                elif cfg.max_episodes and loop.episodes >= cfg.max_episodes:
                    stop_reason = "max_episodes"
                elif cfg.max_env_steps and loop.env_steps >= cfg.max_env_steps:
                    stop_reason = "max_env_steps"
                elif cfg.max_wall_s and wall >= cfg.max_wall_s:
                    stop_reason = "max_wall_s"
                elif interrupt.requested:
                    stop_reason = "interrupted"
        except KeyboardInterrupt:  # a second Ctrl-C, or one outside the main thread: best-effort save
            stop_reason = "interrupted"
        last = out_dir / LAST if saved_at == loop.vec_steps else checkpoint()
    return TrainResult(
        stop_reason=stop_reason, episodes=loop.episodes, env_steps=loop.env_steps, updates=agent.n_updates,
        wall_s=loop.wall_s, mean_reward=float(np.mean(window)) if window else math.nan,
        baseline_reward=baseline_reward, checkpoint=last, actor=agent.actor,
        best_checkpoint=(out_dir / BEST) if (out_dir / BEST).is_file() else None, best_score=loop.best_score,
    )
