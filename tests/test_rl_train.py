"""Training loop: next-step autoreset handling, exact resume, interrupts, logs, learning (toy env)."""

from __future__ import annotations

import csv
import math
import os
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from quadgen.rl import CheckpointError, TrainConfig, load_checkpoint, save_checkpoint, train
from quadgen.rl.checkpoint import LAST, load_actor, publish_last


class ToyTrackingVecEnv:
    """N independent 1-D tracking tasks in the gymnasium vector style with next-step autoreset.

    A point x starts at 0 and must reach a random target r in [-1, 1]; ``x += 0.2 * action[0]``,
    reward ``-|r - x|``.  Observations are 12-dimensional (error, x, r, time, zeros) and actions
    5-dimensional like the gain-tuning env.  Episodes truncate after ``episode_len`` steps and terminate
    when |x| > 2.5.  ``get_state``/``set_state`` (declared exact) make resumes exact.
    """

    metadata = {"autoreset_mode": "NextStep"}
    state_is_exact = True   # get_state holds the running episodes: resumes are bitwise exact

    def __init__(self, num_envs: int, episode_len: int = 20, interrupt_at: int | None = None) -> None:
        self.num_envs, self.episode_len, self.interrupt_at = num_envs, episode_len, interrupt_at
        self.single_action_space = type("Box", (), {"shape": (5,)})()
        self.rng = np.random.default_rng(0)
        self.x, self.r = np.zeros(num_envs), np.zeros(num_envs)
        self.t, self.sq = np.zeros(num_envs, dtype=int), np.zeros(num_envs)
        self.pending = np.zeros(num_envs, dtype=bool)
        self.steps = 0
        self.ignored_actions: list[np.ndarray] = []

    def _new(self, mask: np.ndarray) -> None:
        self.x[mask], self.t[mask], self.sq[mask] = 0.0, 0, 0.0
        self.r[mask] = self.rng.uniform(-1.0, 1.0, int(mask.sum()))

    def _obs(self) -> np.ndarray:
        obs = np.zeros((self.num_envs, 12))
        obs[:, 0], obs[:, 1], obs[:, 2] = self.r - self.x, self.x, self.r
        obs[:, 3] = self.t / self.episode_len
        return obs

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]:
        self.rng = np.random.default_rng(seed)
        self._new(np.ones(self.num_envs, dtype=bool))
        self.pending[:] = False
        return self._obs(), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        self.steps += 1
        if self.interrupt_at is not None and self.steps == self.interrupt_at:
            os.kill(os.getpid(), signal.SIGINT)  # as if the user pressed Ctrl-C during this step
        assert actions.shape == (self.num_envs, 5) and np.all(np.abs(actions) <= 1.0)
        live = ~self.pending
        self.ignored_actions.append(actions[~live].copy())
        self.x[live] += 0.2 * actions[live, 0]
        self.t[live] += 1
        err = self.r - self.x
        self.sq[live] += err[live] ** 2
        reward = np.where(live, -np.abs(err), 0.0)
        terminated = live & (np.abs(self.x) > 2.5)
        truncated = live & (self.t >= self.episode_len) & ~terminated
        done = terminated | truncated
        info = {"rmse": np.where(done, np.sqrt(self.sq / np.maximum(self.t, 1)), np.nan), "_rmse": done}
        self._new(self.pending)  # next-step autoreset of the envs that finished last step
        self.pending = done
        return self._obs(), reward, terminated, truncated, info

    def get_state(self) -> dict[str, Any]:
        return {"x": self.x.copy(), "r": self.r.copy(), "t": self.t.copy(), "sq": self.sq.copy(),
                "pending": self.pending.copy(), "rng": self.rng.bit_generator.state}

    def set_state(self, state: dict[str, Any]) -> None:
        self.x, self.r, self.t, self.sq = (state[k].copy() for k in ("x", "r", "t", "sq"))
        self.pending = state["pending"].copy()
        self.rng.bit_generator.state = state["rng"]


def read_rows(out_dir: Path) -> list[dict[str, str]]:
    with open(out_dir / "episodes.csv", newline="") as f:
        return list(csv.DictReader(f))


def small_cfg(**kw: Any) -> TrainConfig:
    base = dict(num_envs=2, batch_size=32, buffer_size=5000, learning_starts=32, checkpoint_every=0,
                max_episodes=4, reward_window=2, keep_checkpoints=0, reward_margin=0.0, max_wall_s=0.0)
    return TrainConfig(**{**base, **kw})


def actor_params(actor: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in actor.state_dict().values()]


@pytest.mark.parametrize("algorithm", ["ddpg", "td3"])
def test_resume_continues_exactly(tmp_path: Path, algorithm: str) -> None:
    """2 episodes + resume + 2 more == 4 episodes straight, bitwise (same seed)."""
    cfg = small_cfg(algorithm=algorithm, max_episodes=4)
    straight = train(ToyTrackingVecEnv, cfg, tmp_path / "a", progress=False)
    first = train(ToyTrackingVecEnv, cfg.replace(max_episodes=2), tmp_path / "b", progress=False)
    assert first.episodes == 2 and first.stop_reason == "max_episodes"
    resumed = train(ToyTrackingVecEnv, cfg, tmp_path / "b", resume=True, progress=False)
    assert straight.episodes == resumed.episodes == 4
    assert straight.updates == resumed.updates > 0
    for a, b in zip(actor_params(straight.actor), actor_params(resumed.actor), strict=True):
        assert torch.equal(a, b)
    ra, rb = read_rows(tmp_path / "a"), read_rows(tmp_path / "b")
    assert [r["reward"] for r in ra] == [r["reward"] for r in rb]
    assert [r["critic_loss"] for r in ra] == [r["critic_loss"] for r in rb]


def test_interrupt_saves_and_resume_is_exact(tmp_path: Path) -> None:
    """Ctrl-C mid-episode: the step finishes, a checkpoint is written, the resumed run matches."""
    cfg = small_cfg(max_episodes=6)
    straight = train(ToyTrackingVecEnv, cfg, tmp_path / "a", progress=False)
    env_factory = lambda n: ToyTrackingVecEnv(n, interrupt_at=47)  # noqa: E731
    cut = train(env_factory, cfg, tmp_path / "b", progress=False)
    assert cut.stop_reason == "interrupted" and cut.env_steps == 47 * 2 - 2 * 2  # 2 autoreset steps
    assert load_checkpoint(tmp_path / "b" / LAST)["loop"]["vec_steps"] == 47
    resumed = train(ToyTrackingVecEnv, cfg, tmp_path / "b", resume=True, progress=False)
    assert resumed.env_steps == straight.env_steps
    for a, b in zip(actor_params(straight.actor), actor_params(resumed.actor), strict=True):
        assert torch.equal(a, b)


def test_autoreset_transitions_not_stored_and_truncation_bootstraps(tmp_path: Path) -> None:
    env = ToyTrackingVecEnv(3, episode_len=5)
    res = train(lambda n: env, small_cfg(num_envs=3, max_episodes=6, learning_starts=10_000), tmp_path,
                progress=False)
    data = load_checkpoint(tmp_path / LAST)
    replay = data["replay"]
    assert res.episodes == 6 and res.env_steps == 30 and res.updates == 0
    assert replay["size"] == 30                        # 2 x 5 steps x 3 envs, no autoreset steps
    assert not replay["done"].any()                    # truncations stored as non-terminal
    assert sum(len(a) for a in env.ignored_actions) == 3   # one autoreset step between the two rounds
    # obs -> next_obs chains inside an episode, and the first obs of every episode has t = 0
    obs, nxt = replay["obs"].reshape(-1, 3, 12), replay["next_obs"].reshape(-1, 3, 12)
    assert np.allclose(obs[1:5], nxt[0:4]) and np.allclose(obs[6:10], nxt[5:9])
    assert np.allclose(obs[0, :, 3], 0.0) and np.allclose(obs[5, :, 3], 0.0)


def test_logs_and_checkpoints(tmp_path: Path) -> None:
    cfg = small_cfg(max_episodes=8, checkpoint_every=2, keep_checkpoints=2)
    res = train(ToyTrackingVecEnv, cfg, tmp_path, progress=False)
    rows = read_rows(tmp_path)
    assert [int(r["episode"]) for r in rows] == list(range(1, 9))
    assert all(math.isfinite(float(r["rmse_rad"])) for r in rows)
    assert float(rows[-1]["critic_loss"]) >= 0.0
    assert sorted(p.name for p in tmp_path.glob("ckpt_*.pt")) == ["ckpt_000006.pt", "ckpt_000008.pt"]
    assert load_checkpoint(tmp_path / LAST)["loop"]["episodes"] == res.episodes == 8
    assert list(tmp_path.glob("events.out.tfevents.*"))
    assert not list(tmp_path.glob("*.tmp"))


def test_ddpg_learns_toy_tracking(tmp_path: Path) -> None:
    """The reward of the 1-D tracking task improves clearly within a few seconds of training."""
    cfg = small_cfg(num_envs=8, batch_size=64, learning_starts=256, max_episodes=400, reward_window=16,
                    tau=5e-3, ou_sigma=0.3, updates_per_step=1.0)
    res = train(ToyTrackingVecEnv, cfg, tmp_path, baseline_reward=-4.0, progress=False)
    rewards = [float(r["reward"]) for r in read_rows(tmp_path)]
    assert res.stop_reason == "reward", (res, np.mean(rewards[:16]), np.mean(rewards[-16:]))
    assert np.mean(rewards[-16:]) > np.mean(rewards[:16]) + 3.0


def test_resume_refuses_mismatched_checkpoints(tmp_path: Path) -> None:
    cfg = small_cfg(max_episodes=2)
    train(ToyTrackingVecEnv, cfg, tmp_path, progress=False)
    last = tmp_path / LAST
    good = last.read_bytes()
    other = cfg.replace(gamma=0.9, max_episodes=4)
    with pytest.raises(CheckpointError, match=r"last\.pt: configuration differs .*gamma: 0\.99 in the"):
        train(ToyTrackingVecEnv, other, tmp_path, resume=True, progress=False)
    data = load_checkpoint(last)
    data["agent"]["actor"]["fc1.weight"] = torch.zeros(64, 12)
    save_checkpoint(last, data)  # with a fresh digest: the shape check, not the digest, refuses it
    with pytest.raises(CheckpointError, match=r"last\.pt: does not fit this run: .*'fc1\.weight' has shape"):
        train(ToyTrackingVecEnv, cfg.replace(max_episodes=4), tmp_path, resume=True, progress=False)
    last.write_bytes(good[:1000])
    with pytest.raises(CheckpointError, match=r"last\.pt: unreadable"):
        train(ToyTrackingVecEnv, cfg.replace(max_episodes=4), tmp_path, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="no such file"):
        train(ToyTrackingVecEnv, cfg, tmp_path / "empty", resume=True, progress=False)


def test_resume_extends_budget_and_trims_csv(tmp_path: Path) -> None:
    cfg = small_cfg(max_episodes=4, checkpoint_every=2)
    train(ToyTrackingVecEnv, cfg, tmp_path, progress=False)
    (tmp_path / LAST).unlink()
    publish_last(tmp_path / "ckpt_000002.pt", tmp_path)      # pretend we crashed after episode 4's rows
    res = train(ToyTrackingVecEnv, cfg.replace(max_episodes=6), tmp_path, resume=True, progress=False)
    rows = read_rows(tmp_path)
    assert res.episodes == 6 and [int(r["episode"]) for r in rows] == [1, 2, 3, 4, 5, 6]


def test_env_without_state_resumes_with_fresh_episodes(tmp_path: Path) -> None:
    class Stateless:
        """The toy env without get_state/set_state."""

        def __init__(self, n: int) -> None:
            self._env = ToyTrackingVecEnv(n)
            self.num_envs, self.metadata = n, self._env.metadata
            self.reset, self.step = self._env.reset, self._env.step

    cfg = small_cfg(max_episodes=2)
    train(Stateless, cfg, tmp_path, progress=False)
    res = train(Stateless, cfg.replace(max_episodes=4), tmp_path, resume=True, progress=False)
    assert res.episodes == 4 and res.env_steps == 80     # no partial episode counted twice


def test_raw_keyboard_interrupt_still_saves(tmp_path: Path) -> None:
    class Raising(ToyTrackingVecEnv):
        def step(self, actions: np.ndarray) -> Any:
            if self.steps == 30:
                raise KeyboardInterrupt
            return super().step(actions)

    res = train(Raising, small_cfg(max_episodes=10), tmp_path, progress=False)
    assert res.stop_reason == "interrupted" and res.episodes == 2
    assert load_checkpoint(tmp_path / LAST)["loop"]["episodes"] == 2


def test_fractional_updates_obs_scaling_and_progress_bar(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    class Scaled(ToyTrackingVecEnv):
        obs_mean = np.full(12, 0.5)
        obs_scale = np.full(12, 2.0)

    cfg = small_cfg(max_episodes=2, updates_per_step=0.5, learning_starts=0, batch_size=8)
    res = train(Scaled, cfg, tmp_path, baseline_reward=-1.0, progress=True)
    assert res.updates == 8     # 2 envs fill one minibatch at vec step 4; steps 4..20 give 17 x 0.5
    assert torch.equal(res.actor.obs_scale, torch.full((12,), 2.0))
    err = capsys.readouterr().err
    assert "2/2" in err and "baseline -1.0" in err and "rmse" in err


def test_inexact_env_state_restores_sequence_and_starts_fresh_episodes(tmp_path: Path) -> None:
    """An env whose set_state only restores its seed sequence (like GainTuningVecEnv): after a
    mid-episode interrupt the resumed run resets it without a seed and drops the partial episodes."""
    resets: list[int | None] = []

    class SeedOnly(ToyTrackingVecEnv):  # (its state is in fact complete, but it does not say so)
        state_is_exact = False

        def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]:
            resets.append(seed)
            return super().reset(seed if seed is not None else 1234)

    cfg = small_cfg(max_episodes=6)
    cut = train(lambda n: SeedOnly(n, interrupt_at=30), cfg, tmp_path, progress=False)
    assert cut.stop_reason == "interrupted" and cut.episodes == 2
    res = train(SeedOnly, cfg, tmp_path, resume=True, progress=False)
    assert resets[-1] is None and res.episodes == 6
    rows = read_rows(tmp_path)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    # 2 x 29 steps before the cut (the partial episodes of 9 steps are dropped), then fresh 20-step ones
    assert int(rows[2]["env_steps"]) == int(rows[3]["env_steps"]) == 2 * 29 + 2 * 20


def test_state_at_episode_boundary_resumes_exactly_without_declaration(tmp_path: Path) -> None:
    class Undeclared(ToyTrackingVecEnv):
        state_is_exact = False

    cfg = small_cfg(max_episodes=4)
    straight = train(Undeclared, cfg, tmp_path / "a", progress=False)
    train(Undeclared, cfg.replace(max_episodes=2), tmp_path / "b", progress=False)
    resumed = train(Undeclared, cfg, tmp_path / "b", resume=True, progress=False)
    for a, b in zip(actor_params(straight.actor), actor_params(resumed.actor), strict=True):
        assert torch.equal(a, b)


def test_evaluator_keeps_the_best_checkpoint(tmp_path: Path) -> None:
    """best.pt is the checkpoint whose deterministic actor scored best, whatever came after it."""
    scores = iter([1.0, 3.0, 2.0, 0.5])
    seen: list[float] = []

    def evaluator(actor) -> float:
        score = next(scores)
        seen.append(score)
        return score

    cfg = small_cfg(max_episodes=8, checkpoint_every=2, keep_checkpoints=0)
    res = train(ToyTrackingVecEnv, cfg, tmp_path, progress=False, evaluator=evaluator)
    assert seen == [1.0, 3.0, 2.0, 0.5] and res.best_score == 3.0
    assert res.best_checkpoint == tmp_path / "best.pt"
    assert (tmp_path / "best.pt").stat().st_ino == (tmp_path / "ckpt_000004.pt").stat().st_ino
    load_actor(tmp_path / "best.pt")


def test_training_flushes_subnormals_and_restores_the_default(tmp_path: Path) -> None:
    """Subnormal weights made each update ~9x slower after a few thousand of them: train() flushes them."""
    from quadgen.rl.denormals import _libgomp, pool_flushes

    tiny = torch.tensor([1e-39])
    flushed: list[bool] = []
    pool: list[bool] = []

    def evaluator(actor) -> float:
        flushed.append(float((tiny * 1.0).item()) == 0.0)
        pool.append(pool_flushes())  # torch_threads = 2: the intra-op pool's other thread too
        return 0.0

    cfg = small_cfg(max_episodes=4, checkpoint_every=2)
    assert cfg.torch_threads == 2
    train(ToyTrackingVecEnv, cfg, tmp_path, progress=False, evaluator=evaluator)
    assert flushed and all(flushed)
    assert all(pool) or _libgomp() is None
    assert float((tiny * 1.0).item()) != 0.0  # torch's default again after training
    assert not pool_flushes()


def test_initial_action_must_match_the_environment(tmp_path: Path) -> None:
    from quadgen.rl import ConfigError

    with pytest.raises(ConfigError, match="'initial_action' has 3 entries; the environment's actions have 5"):
        train(ToyTrackingVecEnv, small_cfg(max_episodes=2, initial_action=[0.1, 0.2, 0.3]), tmp_path,
              progress=False)
    assert not (tmp_path / LAST).exists()


def test_episode_rows_reach_the_disk_before_the_next_checkpoint(tmp_path: Path) -> None:
    """The CSV is line-buffered: a row is on disk as soon as its episode ends (no checkpoint here
    until the end), so ``tail -f`` shows progress and a crash loses no finished episode's row."""
    seen: list[int] = []

    class Watching(ToyTrackingVecEnv):
        def step(self, actions):
            path = tmp_path / "episodes.csv"
            seen.append(len(read_rows(tmp_path)) if path.exists() else 0)
            return super().step(actions)

    train(Watching, small_cfg(max_episodes=6, checkpoint_every=0), tmp_path, progress=False)
    assert max(seen) >= 4  # rows of earlier episodes were readable while training still ran


def test_confident_selection_starts_from_the_untrained_actor(tmp_path: Path) -> None:
    """With select_confidence > 0 the untrained actor is scored first (ckpt_000000); a checkpoint that is
    better on average but not consistently over the flights does not replace it, a consistent one does."""
    base = np.array([-1.0, -2.0, -3.0, -4.0])
    scores = iter([base, base + [0.5, -0.4, 0.3, -0.3], base + 0.1, base + [0.9, -0.8, 0.0, 0.0]])

    def evaluator(actor) -> np.ndarray:
        return next(scores)

    cfg = small_cfg(max_episodes=6, checkpoint_every=2, keep_checkpoints=0, select_confidence=2.0)
    res = train(ToyTrackingVecEnv, cfg, tmp_path, progress=False, evaluator=evaluator)
    assert (tmp_path / "ckpt_000000.pt").is_file()
    assert (tmp_path / "best.pt").stat().st_ino == (tmp_path / "ckpt_000004.pt").stat().st_ino
    assert res.best_score == float(np.mean(base + 0.1))
    load_actor(tmp_path / "best.pt")
