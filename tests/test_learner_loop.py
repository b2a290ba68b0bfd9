"""The training loop's schedule (quadgen/rl/steps.py): the env step overlapped with the gradient steps in a
worker thread, deterministic, the loop of before selectable, snapshots for learning curves (toy env)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from quadgen.rl import train
from tests.test_rl_train import ToyTrackingVecEnv, actor_params, small_cfg


class RecordingEnv(ToyTrackingVecEnv):
    """The toy env, remembering which thread stepped it; raises at step ``fail_at``."""

    def __init__(self, num_envs: int, fail_at: int | None = None) -> None:
        super().__init__(num_envs)
        self.threads: set[str] = set()
        self.fail_at = fail_at
        self.closed = False

    def step(self, actions: np.ndarray):
        self.threads.add(threading.current_thread().name)
        if self.fail_at is not None and self.steps + 1 == self.fail_at:
            raise RuntimeError("simulator failed")
        return super().step(actions)

    def close(self) -> None:
        self.closed = True


def test_overlap_steps_the_env_in_a_worker_and_is_reproducible(tmp_path: Path) -> None:
    envs: list[RecordingEnv] = []

    def factory(n: int) -> RecordingEnv:
        envs.append(RecordingEnv(n))
        return envs[-1]

    cfg = small_cfg(max_episodes=6, overlap_env=True)
    a = train(factory, cfg, tmp_path / "a", progress=False)
    b = train(factory, cfg, tmp_path / "b", progress=False)
    assert envs[0].threads and all(name.startswith("quadgen-env") for name in envs[0].threads)
    assert a.updates == b.updates > 0
    for x, y in zip(actor_params(a.actor), actor_params(b.actor), strict=True):
        assert torch.equal(x, y)
    seq = train(factory, cfg.replace(overlap_env=False), tmp_path / "c", progress=False)
    assert envs[2].threads == {threading.main_thread().name}
    # overlapped, a step's gradient steps see the buffer before that step: the first one comes a step later
    assert seq.env_steps == a.env_steps and seq.updates == a.updates + 1


@pytest.mark.parametrize("overlap", [True, False])
def test_fused_and_autograd_learners_train_the_same_agent(tmp_path: Path, overlap: bool) -> None:
    """Through the whole loop (sampling, steps, targets, loss logs) the two learners agree."""
    cfg = small_cfg(max_episodes=6, overlap_env=overlap)
    fused = train(ToyTrackingVecEnv, cfg, tmp_path / "f", progress=False)
    auto = train(ToyTrackingVecEnv, cfg.replace(learner="autograd"), tmp_path / "a", progress=False)
    assert fused.updates == auto.updates > 0
    for x, y in zip(actor_params(fused.actor), actor_params(auto.actor), strict=True):
        assert torch.allclose(x, y, rtol=1e-4, atol=1e-6)
    rows = [(tmp_path / d / "episodes.csv").read_text().splitlines() for d in ("f", "a")]
    losses = [[float(r.split(",")[5]) for r in rs[1:] if r.split(",")[5]] for rs in rows]
    assert len(losses[0]) == len(losses[1]) > 0 and np.allclose(losses[0], losses[1], rtol=1e-4)


def test_a_failing_env_step_in_the_worker_stops_training_with_its_error(tmp_path: Path) -> None:
    envs: list[RecordingEnv] = []

    def factory(n: int) -> RecordingEnv:
        envs.append(RecordingEnv(n, fail_at=30))
        return envs[-1]

    with pytest.raises(RuntimeError, match="simulator failed"):
        train(factory, small_cfg(max_episodes=6, overlap_env=True), tmp_path / "r", progress=False)
    assert envs[0].closed and not any(t.name.startswith("quadgen-env") for t in threading.enumerate())


def test_overlapped_run_resumes_exactly(tmp_path: Path) -> None:
    """Checkpoints lie between the two halves of no iteration: 2 + 2 episodes == 4 straight, bitwise."""
    cfg = small_cfg(max_episodes=4, overlap_env=True)
    straight = train(ToyTrackingVecEnv, cfg, tmp_path / "a", progress=False)
    train(ToyTrackingVecEnv, cfg.replace(max_episodes=2), tmp_path / "b", progress=False)
    resumed = train(ToyTrackingVecEnv, cfg, tmp_path / "b", resume=True, progress=False)
    assert straight.updates == resumed.updates > 0
    for x, y in zip(actor_params(straight.actor), actor_params(resumed.actor), strict=True):
        assert torch.equal(x, y)


def test_snapshots_come_at_the_requested_wall_interval(tmp_path: Path) -> None:
    seen: list[tuple[float, int]] = []
    counts: list[dict[str, int]] = []

    def snapshot(wall: float, actor: torch.nn.Module, count: dict[str, int]) -> None:
        seen.append((wall, actor.act_dim))
        counts.append(count)

    res = train(ToyTrackingVecEnv, small_cfg(max_episodes=4), tmp_path / "r", progress=False,
                snapshot=snapshot, snapshot_every_s=1e-9)
    assert len(seen) == 20 + 1 + 20 and seen[0][1] == 5  # every vec step: 2 x 2 episodes of 20, one autoreset
    assert all(b[0] >= a[0] for a, b in zip(seen, seen[1:], strict=False)) and res.episodes == 4
    assert counts[0] == {"updates": 0, "env_steps": 2, "episodes": 0} and counts[-1]["updates"] == res.updates
    few: list[tuple[float, int]] = []
    train(ToyTrackingVecEnv, small_cfg(max_episodes=4), tmp_path / "s", progress=False,
          snapshot=lambda w, a, c: few.append((w, 0)), snapshot_every_s=3600.0)
    assert len(few) == 1  # the first step only
    with pytest.raises(ValueError, match="snapshot_every_s"):
        train(ToyTrackingVecEnv, small_cfg(), tmp_path / "t", progress=False, snapshot=snapshot, snapshot_every_s=0)


def test_two_torch_threads_at_table5_batch_are_reproducible(tmp_path: Path) -> None:
    """The default torch_threads = 2 splits the batch-1024 products over two threads: a fixed seed still
    gives the same agent, tensor for tensor."""
    cfg = small_cfg(num_envs=16, batch_size=1024, learning_starts=1024, buffer_size=4096, max_episodes=0,
                    max_env_steps=16 * 64 + 16 * 24)
    assert cfg.torch_threads == 2
    a = train(ToyTrackingVecEnv, cfg, tmp_path / "a", progress=False)
    b = train(ToyTrackingVecEnv, cfg, tmp_path / "b", progress=False)
    assert a.updates == b.updates > 20
    for x, y in zip(actor_params(a.actor), actor_params(b.actor), strict=True):
        assert torch.equal(x, y)
