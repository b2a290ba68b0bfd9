"""Ornstein-Uhlenbeck noise statistics (MATLAB sqrt(Ts) scaling) and the replay ring buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadgen.rl import OUNoise, ReplayBuffer


def test_ou_stationary_std_and_first_step() -> None:
    theta, sigma, ts = 0.15, 0.3, 0.05
    noise = OUNoise(4000, 5, np.random.default_rng(0), theta=theta, sigma=sigma, Ts=ts)
    first = noise.sample()
    assert np.std(first) == pytest.approx(sigma * math.sqrt(ts), rel=0.03)
    for _ in range(1500):        # ~11 correlation times 1 / (theta Ts)
        x = noise.sample()
    expected = sigma * math.sqrt(ts) / math.sqrt(2 * theta * ts)
    assert noise.stationary_std == pytest.approx(expected, rel=0.01)
    assert np.std(x) == pytest.approx(noise.stationary_std, rel=0.03)
    assert abs(np.mean(x)) < 0.02
    # lag-1 autocorrelation 1 - theta Ts
    y = noise.sample()
    assert np.corrcoef(x.ravel(), y.ravel())[0, 1] == pytest.approx(1 - theta * ts, abs=0.003)


def test_ou_reset_decay_and_state() -> None:
    noise = OUNoise(3, 5, np.random.default_rng(1), sigma=0.3, sigma_decay=0.1, sigma_min=0.2)
    noise.sample()
    noise.reset(np.array([True, False, False]))
    assert np.all(noise.x[0] == 0.0) and np.all(noise.x[1] != 0.0)
    for _ in range(20):
        noise.sample()
    assert noise.sigma == 0.2
    state = noise.state_dict()
    a = noise.sample()
    noise.load_state_dict(state)
    assert np.array_equal(noise.sample(), a)


def test_replay_wraps_and_samples() -> None:
    buf = ReplayBuffer(10, 12, 5)
    for k in range(3):
        n = 4
        v = np.arange(k * n, (k + 1) * n, dtype=float)
        col = v[:, None]
        buf.add(np.repeat(col, 12, 1), np.repeat(col, 5, 1), v, col + np.zeros(12), v * 0)
    assert len(buf) == 10 and buf.pos == 2
    assert buf.rew.tolist() == [10, 11, 2, 3, 4, 5, 6, 7, 8, 9]   # the two oldest overwritten
    batch = buf.sample(64, np.random.default_rng(0))
    assert batch["obs"].shape == (64, 12) and batch["act"].shape == (64, 5) and batch["rew"].shape == (64,)
    assert np.all(batch["obs"][:, 0] == batch["rew"]) and batch["obs"].dtype == np.float32


def test_replay_state_is_compact_and_round_trips() -> None:
    buf = ReplayBuffer(1000, 12, 5)
    rng = np.random.default_rng(0)
    buf.add(rng.normal(size=(7, 12)), rng.normal(size=(7, 5)), rng.normal(size=7), rng.normal(size=(7, 12)),
            np.zeros(7))
    state = buf.state_dict()
    assert state["obs"].shape == (7, 12)
    other = ReplayBuffer(1000, 12, 5)
    other.load_state_dict(state)
    a, b = buf.sample(5, np.random.default_rng(3)), other.sample(5, np.random.default_rng(3))
    assert all(np.array_equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(999, 12, 5).load_state_dict(state)
