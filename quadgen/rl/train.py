"""The DDPG / TD3 training loop over a batched vector environment (docs/spec.md section 5; CleanRL-style).

Read top to bottom, :func:`train` is: seed -> build env, agent, buffer, noise (or restore them from
``out_dir/last.pt``) -> loop { act with OU noise, step all N envs, store the live transitions, take
``updates_per_step`` gradient steps, log finished episodes, checkpoint, check the stop rules }.
With ``overlap_env`` the env step runs in a worker thread while the gradient steps of that iteration
run on the buffer as it was before the step (:mod:`quadgen.rl.steps`); the schedule is deterministic
either way.  ``learner`` picks the hand-written or the autograd gradient step
(:mod:`quadgen.rl.fused`, docs/training_speed.md).

Vector-env conventions (CONTRACTS.md, gymnasium "next-step" autoreset): after a step that returns
``terminated | truncated`` for env i, the next ``step`` ignores env i's action and returns its reset
observation with reward 0.  That transition is not stored.  Truncation (the 900-step time limit) is
stored as non-terminal so the critic bootstraps through it; only ``terminated`` sets ``done``.

Training stops when the mean reward of the last ``reward_window`` episodes exceeds
``baseline_reward + reward_margin`` (the manual-gain episode reward, docs/spec.md section 5), or at a budget.
Resuming a run whose budget is already spent (or whose reward rule already fired) is refused
(:class:`BudgetSpent`) before anything is written.  A resume reads ``out_dir/last.pt``, or the
checkpoint ``resume_from`` names (e.g. a ``ckpt_XXXXXX.pt`` of the run when ``last.pt`` is damaged:
the error for a damaged one names the intact numbered checkpoints beside it,
:func:`load_resume_checkpoint`); the episodes logged after that checkpoint are dropped, and the
numbered checkpoints after it are replaced as the run reaches them.
Ctrl-C (or SIGTERM) finishes the current step, writes a checkpoint and returns with
``stop_reason = "interrupted"`` and the signal; ``resume=True`` then continues
exactly (bitwise, same machine and thread count) when the env offers ``get_state()/set_state()`` and
either the checkpoint lies between episodes of every env (periodic checkpoints of an env whose vehicles
all end together) or the env sets ``state_is_exact = True`` (its state includes running episodes).
Otherwise the resumed run restores what env state there is (e.g. a seed sequence), resets the env
and starts fresh episodes.

Files in ``out_dir``: ``episodes.csv`` (one row per finished episode: episode, env_steps, wall_s,
reward, rmse_rad, critic_loss, actor_loss), TensorBoard events, ``config.toml``, ``ckpt_XXXXXX.pt``,
``last.pt`` and ``best.pt`` (see :mod:`quadgen.rl.checkpoint`).  One run per folder
(:mod:`quadgen.rl.run_folder`): a fresh run into a folder holding another is refused unless
``overwrite=True``, and the folder is locked while the run writes to it.  A checkpoint that cannot be
written (a full disk) stops training at once with :class:`CheckpointWriteError`; the checkpoints
written before it stay intact.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import random
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from quadgen.io.atomic import OutputError, describe, write_text
from quadgen.rl.agent import DDPGAgent
from quadgen.rl.checkpoint import (
    BEST,
    LAST,
    CheckpointError,
    checkpoint_name,
    intact_checkpoints,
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
    check_device,
    config_differences,
    config_from_dict,
    save_train_config,
)
from quadgen.rl.denormals import flush_denormals
from quadgen.rl.networks import ACT_DIM
from quadgen.rl.noise import OUNoise
from quadgen.rl.replay import ReplayBuffer
from quadgen.rl.run_folder import RunFolderError, clear_run, lock_run_folder, remove_stale_run_temps, run_files
from quadgen.rl.selection import improves
from quadgen.rl.steps import EnvSteps, GradientSteps

if TYPE_CHECKING:
    from quadgen.rl.networks import Actor

CSV_NAME = "episodes.csv"
CSV_COLUMNS = ("episode", "env_steps", "wall_s", "reward", "rmse_rad", "critic_loss", "actor_loss")
#: Columns of older episodes.csv files, renamed when a resumed run rewrites the file.
_LEGACY_COLUMNS = {"rmse": "rmse_rad"}


class BudgetSpent(ConfigError):
    """A resumed run has nothing left to do: its budget is spent or its reward rule has fired."""


class CheckpointWriteError(CheckpointError):
    """Training stopped because a checkpoint could not be written; the checkpoints before it are intact."""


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
    interrupt_signal: int | None = None  # signal.SIGINT or SIGTERM when stop_reason is "interrupted"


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
    """First Ctrl-C (or SIGTERM) only sets a flag (the loop stops at the end of the step); a second one
    interrupts.  ``signum`` remembers which signal asked to stop."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested, self.signum = True, signum

    def __enter__(self) -> _DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)


@contextlib.contextmanager
def _closing(*resources: Any) -> Iterator[None]:
    """Close the progress bar, the logs and the env however the loop ends (every one of them; a
    failure to close is raised only when nothing else is on its way out)."""
    failure: BaseException | None = None
    try:
        yield
    except BaseException as exc:
        failure = exc
        raise
    finally:
        first: BaseException | None = None
        for r in resources:
            if callable(getattr(r, "close", None)):
                try:
                    r.close()
                except Exception as exc:  # noqa: BLE001 - every resource is closed, the first error kept
                    first = first or exc
        if first is not None and failure is None:
            raise first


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
        from torch.utils.tensorboard import SummaryWriter

        path = self.path = out_dir / CSV_NAME
        if resume_episode is not None and path.exists():
            with open(path, newline="") as f:  # drop rows written after the checkpoint we resume from
                rows = [{_LEGACY_COLUMNS.get(k, k): v for k, v in r.items()} for r in csv.DictReader(f)
                        if int(r["episode"]) <= resume_episode]
            buf = io.StringIO()
            w = csv.DictWriter(buf, CSV_COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
            write_text(path, buf.getvalue(), newline="")
        new = not path.exists()
        # Line-buffered: each episode's row is on disk at once (``tail -f`` shows progress, a crash
        # between checkpoints loses no row), not only at the next checkpoint.
        self._file = open(path, "a", newline="", buffering=1)  # noqa: SIM115 (closed by close())
        self._csv = csv.writer(self._file)
        if new:
            self._write(CSV_COLUMNS)
        self.tb = SummaryWriter(log_dir=str(out_dir), purge_step=purge_step)

    def _write(self, row: Any) -> None:
        try:
            self._csv.writerow(row)
        except OSError as exc:
            raise OutputError(self.path, describe(exc), exc.errno) from exc

    def episode(self, row: tuple[Any, ...]) -> None:
        self._write(["" if isinstance(v, float) and math.isnan(v) else v for v in row])

    def scalars(self, step: int, values: dict[str, float]) -> None:
        for tag, value in values.items():
            if not math.isnan(value):
                self.tb.add_scalar(tag, value, step)

    def flush(self) -> None:
        try:
            self._file.flush()
        except OSError as exc:
            raise OutputError(self.path, describe(exc), exc.errno) from exc
        self.tb.flush()

    def close(self) -> None:
        self._file.close()
        self.tb.close()


def _payload(cfg: TrainConfig, agent: DDPGAgent, buffer: ReplayBuffer, noise: OUNoise,
             replay_rng: np.random.Generator, loop: LoopState, env: Any, baseline: float | None) -> dict:
    import torch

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
    import torch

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


def _stop_reason(cfg: TrainConfig, loop: LoopState, window: deque[float], baseline_reward: float | None,
                 wall: float) -> str:
    """The stop rule that holds now ("" while training goes on): reward, then the budgets."""
    if (baseline_reward is not None and len(window) >= cfg.reward_window
            and float(np.mean(window)) > baseline_reward + cfg.reward_margin):
        return "reward"
    if cfg.max_episodes and loop.episodes >= cfg.max_episodes:
        return "max_episodes"
    if cfg.max_env_steps and loop.env_steps >= cfg.max_env_steps:
        return "max_env_steps"
    if cfg.max_wall_s and wall >= cfg.max_wall_s:
        return "max_wall_s"
    return ""


_SPENT = {
    "reward": "its mean reward already passed the baseline by reward_margin ({cfg.reward_margin:g})",
    "max_episodes": "its budget is spent: {loop.episodes} episodes of max_episodes = {cfg.max_episodes}",
    "max_env_steps": "its budget is spent: {loop.env_steps} env steps of max_env_steps = {cfg.max_env_steps}",
    "max_wall_s": "its budget is spent: {loop.wall_s:.0f} s of max_wall_s = {cfg.max_wall_s:g} s",
}


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` are one file (``last.pt`` is a hard link to its numbered checkpoint)."""
    try:
        return a.samefile(b)
    except OSError:
        return False


def load_resume_checkpoint(path: str | Path, map_location: Any = "cpu") -> dict[str, Any]:
    """:func:`~quadgen.rl.checkpoint.load_checkpoint` for a resume: when the checkpoint is missing or
    damaged, the CheckpointError also names the intact numbered checkpoints beside it (newest first)
    and how to continue from one."""
    path = Path(path)
    try:
        return load_checkpoint(path, map_location=map_location)
    except CheckpointError as exc:
        intact = [p for p in intact_checkpoints(path.parent) if p.name != path.name and not _same_file(p, path)]
        if not intact:
            raise
        names = ", ".join(p.name for p in intact[:3]) + (f" and {len(intact) - 3} older" if len(intact) > 3 else "")
        raise CheckpointError(exc.path, f"{exc.problem}; intact beside it: {names}: continue the run from the newest "
                                        f"with --resume-from {intact[0]}") from exc


def spent_budget(cfg: TrainConfig, checkpoint: Mapping[str, Any], out_dir: str | Path = "") -> None:
    """BudgetSpent when the run whose checkpoint data this is has nothing left to do under ``cfg``'s
    budgets (checked before a resume flies anything; the reward rule is checked by :func:`train`)."""
    state = checkpoint.get("loop", {})
    loop = LoopState(obs=np.zeros((0, 0)), ep_return=np.zeros(0), ep_len=np.zeros(0), autoreset=np.zeros(0),
                     episodes=int(state.get("episodes", 0)), env_steps=int(state.get("env_steps", 0)),
                     wall_s=float(state.get("wall_s", 0.0)))
    reason = _stop_reason(cfg, loop, deque(), None, loop.wall_s)
    if reason:
        raise BudgetSpent(f"{out_dir}: nothing to resume, {_SPENT[reason].format(cfg=cfg, loop=loop)}; give it a "
                          "larger budget (--episodes, --max-wall-s or the config's max_*) to go on")


class _Progress:
    """The progress bar: a total with its unit (episodes, env steps or seconds of the wall budget), the
    elapsed time, an ETA, and the mean reward, RMSE and speed with their units."""

    def __init__(self, cfg: TrainConfig, loop: LoopState, enabled: bool) -> None:
        if cfg.max_episodes:
            self.kind, total, unit, initial = "episodes", cfg.max_episodes, " episodes", loop.episodes
        elif cfg.max_env_steps:
            self.kind, total, unit, initial = "env_steps", cfg.max_env_steps, " env steps", loop.env_steps
        else:
            self.kind, total, unit, initial = "wall_s", max(1, math.ceil(cfg.max_wall_s)), " s", int(loop.wall_s)
        fmt = ("{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt}" + unit
               + " [{elapsed} elapsed, {remaining} left]{postfix}")
        self.bar = tqdm(total=total, initial=min(initial, total), disable=not enabled, dynamic_ncols=True,
                        desc=cfg.algorithm, bar_format=fmt, unit=unit.strip())

    def update(self, loop: LoopState, wall: float) -> None:
        value = {"episodes": loop.episodes, "env_steps": loop.env_steps, "wall_s": int(wall)}[self.kind]
        self.bar.update(max(0, min(value, int(self.bar.total)) - self.bar.n))

    def postfix(self, text: str) -> None:
        self.bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        self.bar.close()


def train(
    env_factory: Callable[[int], Any],
    cfg: TrainConfig,
    out_dir: str | Path,
    baseline_reward: float | None = None,
    resume: bool = False,
    progress: bool = True,
    evaluator: Callable[[Actor], float] | None = None,
    overwrite: bool = False,
    extra_files: Mapping[str, str] | None = None,
    snapshot: Callable[[float, Actor, dict[str, int]], None] | None = None,
    snapshot_every_s: float = 5.0,
    resume_from: str | Path | None = None,
) -> TrainResult:
    """Train a DDPG/TD3 agent on ``env_factory(cfg.num_envs)``; write logs and checkpoints to ``out_dir``.

    ``baseline_reward``: the manual-gain episode reward; None disables the reward stop rule.
    ``resume``: continue from ``out_dir/last.pt`` (budget, stop and checkpoint fields of ``cfg`` may
    differ from the checkpoint's, nothing else); :class:`BudgetSpent` when nothing is left to do.
    ``resume_from``: with ``resume``, the checkpoint to continue from instead of ``out_dir/last.pt``.
    ``overwrite``: a fresh run into a folder holding another run deletes the old run's files first
    (else :class:`~quadgen.rl.run_folder.RunFolderError`, before anything is written).
    ``evaluator``: scores the deterministic actor (higher is better, e.g. minus the RMSE of a greedy
    flight; a number, or one number per flight) at every checkpoint; the best-scoring checkpoint is
    kept as ``out_dir/best.pt`` (the agent a user ships, as MATLAB's SaveAgentCriteria would). With
    ``cfg.select_confidence > 0`` the untrained actor is checkpointed and scored first, and a later
    checkpoint replaces best.pt only when it is better by that many paired standard errors
    (:func:`quadgen.rl.selection.improves`). It must not touch the training RNGs.
    ``extra_files``: ``{name: text}`` written (atomically) into ``out_dir`` beside ``config.toml``.
    ``snapshot``: called as ``snapshot(wall_s, actor, counts)`` (``counts``: updates, env_steps, episodes
    so far) at the first step and then every ``snapshot_every_s`` seconds of training (e.g. to copy the
    actor's weights for an offline learning curve, ``bench/time_to_quality.py``); it must be quick and
    must not touch the training RNGs.
    """
    out_dir = Path(out_dir)
    if snapshot is not None and not snapshot_every_s > 0:
        raise ValueError(f"snapshot_every_s must be > 0, got {snapshot_every_s}")
    check_device(cfg)
    if out_dir.exists() and not out_dir.is_dir():
        raise RunFolderError(f"{out_dir}: exists and is a file, not a folder")
    source = Path(resume_from) if resume_from is not None else out_dir / LAST
    if resume:
        if not source.is_file():
            load_resume_checkpoint(source)  # the reason, in one CheckpointError (missing, a folder)
    elif run_files(out_dir) and not overwrite:
        raise RunFolderError(
            f"{out_dir} already holds a training run ({', '.join(p.name for p in run_files(out_dir)[:4])}"
            f"{', ...' if len(run_files(out_dir)) > 4 else ''}): continue it with --resume, replace it with "
            "--force, or choose another --out")
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(out_dir, describe(exc), exc.errno) from exc
    try:
        with lock_run_folder(out_dir):
            remove_stale_run_temps(out_dir)
            return _train_locked(env_factory, cfg, out_dir, baseline_reward, source if resume else None, progress,
                                 evaluator, overwrite, dict(extra_files or {}), snapshot, snapshot_every_s)
    except BaseException:
        if created:  # nothing of the run was written: leave no empty folder behind
            with contextlib.suppress(OSError):
                if {p.name for p in out_dir.iterdir()} <= {".lock"}:
                    (out_dir / ".lock").unlink(missing_ok=True)
                    out_dir.rmdir()
        raise


def _train_locked(env_factory: Callable[[int], Any], cfg: TrainConfig, out_dir: Path,
                  baseline_reward: float | None, source: Path | None, progress: bool,
                  evaluator: Callable[[Actor], float] | None, overwrite: bool,
                  extra_files: dict[str, str],
                  snapshot: Callable[[float, Actor, dict[str, int]], None] | None = None,
                  snapshot_every_s: float = 5.0) -> TrainResult:
    """:func:`train` in a folder this process holds locked; ``source``: the checkpoint a resume continues
    from (None: a fresh run)."""
    import torch

    resume = source is not None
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
    buffer = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim, device=agent.device)
    noise = OUNoise(n_envs, act_dim, np.random.default_rng(noise_seed), theta=cfg.ou_theta,
                    sigma=cfg.ou_sigma, Ts=cfg.Ts, mu=cfg.ou_mu, sigma_decay=cfg.ou_sigma_decay,
                    sigma_min=cfg.ou_sigma_min)
    loop = LoopState(obs=obs, ep_return=np.zeros(n_envs), ep_len=np.zeros(n_envs, dtype=np.int64),
                     autoreset=np.zeros(n_envs, dtype=bool))

    if source is not None:
        data = load_resume_checkpoint(source, map_location=agent.device)
        restored = _restore(source, data, cfg, agent, buffer, noise, replay_rng, loop, env)
        spent = _stop_reason(cfg, loop, deque(loop.window, maxlen=cfg.reward_window), baseline_reward,
                             loop.wall_s)
        if spent:
            raise BudgetSpent(f"{out_dir}: nothing to resume, {_SPENT[spent].format(cfg=cfg, loop=loop)}; "
                              "give it a larger budget (--episodes, --max-wall-s or the config's max_*) to go on")
        if restored != "exact":
            # Start fresh episodes and drop the partial ones: with the env's restored seed sequence
            # where it has one, else with a new seed.
            obs, _ = env.reset(seed=None if restored == "state" else cfg.seed + loop.env_steps + 1)
            loop.obs, loop.autoreset = np.asarray(obs), np.zeros(n_envs, dtype=bool)
            loop.ep_return[:], loop.ep_len[:] = 0.0, 0
            noise.reset()
    elif overwrite:
        clear_run(out_dir)
    save_train_config(cfg, out_dir / "config.toml")
    for name, text in extra_files.items():
        write_text(out_dir / name, text)

    logs = _Logs(out_dir, loop.episodes if resume else None, loop.env_steps + 1 if resume else None)
    bar = _Progress(cfg, loop, progress)
    window: deque[float] = deque(loop.window, maxlen=cfg.reward_window)
    rmse_window: deque[float] = deque(loop.rmse_window, maxlen=cfg.reward_window)
    mean_reward = float(np.mean(window)) if window else math.nan
    t_start, wall_before = time.perf_counter(), loop.wall_s
    rate_t, rate_steps, rate_updates = t_start, loop.env_steps, agent.n_updates
    steps_per_s = updates_per_s = math.nan
    stop_reason = ""
    saved_at = -1  # vec_steps of the newest checkpoint written by this call
    saved_episode = loop.last_ckpt_episode if resume else None  # episodes of the newest complete last.pt

    def checkpoint() -> Path:
        """Score the actor, then write the checkpoint (carrying the updated best score), last.pt and best.pt."""
        nonlocal saved_at, saved_episode
        loop.window, loop.rmse_window = list(window), list(rmse_window)
        loop.wall_s = wall_before + time.perf_counter() - t_start
        loop.last_ckpt_episode = loop.episodes
        learn.flush(loop)
        better = False
        if evaluator is not None:
            scores = np.atleast_1d(np.asarray(evaluator(agent.actor), dtype=float)).ravel()
            score = float(scores.mean())
            logs.scalars(loop.env_steps, {"eval/score": score})
            better = improves(scores, loop.best_scores, loop.best_score, cfg.select_confidence)
            if better:
                loop.best_score, loop.best_scores = score, scores.tolist()
        try:
            ckpt = save_checkpoint(out_dir / checkpoint_name(loop.episodes),
                                   _payload(cfg, agent, buffer, noise, replay_rng, loop, env, baseline_reward))
            last = publish_last(ckpt, out_dir)
            if better:
                publish_last(ckpt, out_dir, name=BEST)
        except CheckpointError as exc:
            before = (f"the last complete checkpoint, {out_dir / LAST} (episode {saved_episode}), is intact; "
                      "make room and continue with --resume" if saved_episode is not None
                      else "no checkpoint of this run was written")
            raise CheckpointWriteError(exc.path, f"{exc.problem}; training stopped after {loop.episodes} "
                                                 f"episodes ({loop.env_steps} env steps); {before}") from exc
        prune_checkpoints(out_dir, cfg.keep_checkpoints)
        logs.flush()
        saved_at, saved_episode = loop.vec_steps, loop.episodes
        return last

    learn = GradientSteps(agent, buffer, cfg, replay_rng)
    env_steps = EnvSteps(env, cfg.overlap_env)
    next_snapshot = time.perf_counter()
    with _DeferredInterrupt() as interrupt, _closing(bar, logs, env_steps, env), flush_denormals():
        if evaluator is not None and cfg.select_confidence > 0 and loop.vec_steps == 0:
            checkpoint()  # the untrained (e.g. warm-started) actor is the first incumbent of best.pt
        try:
            while not stop_reason:
                # 1. Act: deterministic policy plus OU exploration noise, clipped to the action bounds.
                actions = np.clip(agent.act(loop.obs) + noise.sample(), -1.0, 1.0)
                # 2. Step all N envs; with overlap_env the gradient steps run meanwhile (on the buffer as it
                #    was before this step: steps.py), else after the new transitions are stored (step 4).
                env_steps.begin(actions)
                if cfg.overlap_env:
                    try:
                        learn.run(loop)
                    finally:
                        stepped = env_steps.end()
                else:
                    stepped = env_steps.end()
                next_obs, reward, terminated, truncated, info = stepped
                next_obs = np.asarray(next_obs)
                terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
                reward = np.asarray(reward, dtype=float)

                # 3. Store the live transitions (not the autoreset ones); only termination ends bootstrapping.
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

                # 4. Learn: updates_per_step gradient steps once the buffer holds learning_starts transitions.
                if not cfg.overlap_env:
                    learn.run(loop)
                if snapshot is not None and time.perf_counter() >= next_snapshot:
                    snapshot(wall_before + time.perf_counter() - t_start, agent.actor,
                             {"updates": agent.n_updates, "env_steps": loop.env_steps, "episodes": loop.episodes})
                    next_snapshot += snapshot_every_s

                # 5. Bookkeeping of finished episodes: CSV, TensorBoard, progress bar.
                wall = wall_before + time.perf_counter() - t_start
                if done.any():
                    learn.flush(loop)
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
                    base = f" (baseline {baseline_reward:.1f})" if baseline_reward is not None else ""
                    rmse = f", rmse {mean_rmse:.3g} rad" if rmse_window else ""
                    bar.postfix(f"episode {loop.episodes}, mean reward {mean_reward:.1f}{base}{rmse}, "
                                f"{steps_per_s:.0f} env-steps/s, {updates_per_s:.0f} updates/s")
                    if cfg.checkpoint_every and loop.episodes // cfg.checkpoint_every > (
                            loop.last_ckpt_episode // cfg.checkpoint_every):
                        checkpoint()  # a failure stops training (CheckpointWriteError), the earlier ones stay
                bar.update(loop, wall)

                # 6. Stop rules.
                stop_reason = _stop_reason(cfg, loop, window, baseline_reward, wall)
                if not stop_reason and interrupt.requested:
                    stop_reason = "interrupted"
        except KeyboardInterrupt:  # a second Ctrl-C, or one outside the main thread: best-effort save
            stop_reason = "interrupted"
        last = out_dir / LAST if saved_at == loop.vec_steps else checkpoint()
    return TrainResult(
        stop_reason=stop_reason, episodes=loop.episodes, env_steps=loop.env_steps, updates=agent.n_updates,
        wall_s=loop.wall_s, mean_reward=float(np.mean(window)) if window else math.nan,
        baseline_reward=baseline_reward, checkpoint=last, actor=agent.actor,
        best_checkpoint=(out_dir / BEST) if (out_dir / BEST).is_file() else None, best_score=loop.best_score,
        interrupt_signal=(interrupt.signum or signal.SIGINT) if stop_reason == "interrupted" else None,
    )
