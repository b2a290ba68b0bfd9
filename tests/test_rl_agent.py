"""DDPG / TD3 update steps: the critic fits a fixed batch, TD3 delays the actor, L2 only on weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from quadgen.rl import DDPGAgent, TrainConfig


def fixed_batch(n: int = 256, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 12)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(n, 5)).astype(np.float32)
    return {"obs": obs, "act": act, "rew": (obs[:, 0] - act[:, 0]).astype(np.float32),
            "next_obs": rng.normal(size=(n, 12)).astype(np.float32),
            "done": (rng.random(n) < 0.1).astype(np.float32)}


@pytest.mark.parametrize("algorithm", ["ddpg", "td3"])
def test_updates_lower_critic_loss_on_fixed_batch(algorithm: str) -> None:
    torch.manual_seed(0)
    agent = DDPGAgent(TrainConfig(algorithm=algorithm, batch_size=256), np.zeros(12), np.ones(12))
    batch = fixed_batch()
    losses = [agent.update(batch)[0] for _ in range(60)]
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_td3_policy_delay_and_ddpg_every_step() -> None:
    torch.manual_seed(0)
    td3 = DDPGAgent(TrainConfig(algorithm="td3", policy_delay=2), np.zeros(12), np.ones(12))
    ddpg = DDPGAgent(TrainConfig(), np.zeros(12), np.ones(12))
    batch = fixed_batch(64)
    assert [td3.update(batch)[1] is None for _ in range(4)] == [True, False, True, False]
    assert all(ddpg.update(batch)[1] is not None for _ in range(3))
    assert len(td3.critics) == 2 and len(ddpg.critics) == 1


def test_l2_on_weights_only_and_targets_track_slowly() -> None:
    torch.manual_seed(0)
    agent = DDPGAgent(TrainConfig(tau=1e-3), np.zeros(12), np.ones(12))
    groups = agent.critic_opt.param_groups
    assert groups[0]["weight_decay"] == 1e-5 and all(p.ndim == 2 for p in groups[0]["params"])
    assert groups[1]["weight_decay"] == 0.0 and all(p.ndim == 1 for p in groups[1]["params"])
    assert groups[0]["eps"] == 1e-8 and groups[0]["lr"] == 1e-3
    before = agent.actor_target.fc1.weight.clone()
    agent.update(fixed_batch(64))
    online, target = agent.actor.fc1.weight, agent.actor_target.fc1.weight
    assert torch.allclose(target, 0.999 * before + 1e-3 * online, atol=1e-7)
    assert not target.requires_grad



def test_act_matches_actor_and_follows_updates() -> None:
    torch.manual_seed(0)
    agent = DDPGAgent(TrainConfig(), np.linspace(-1, 1, 12), np.full(12, 2.0))
    obs = np.random.default_rng(0).normal(size=(16, 12))
    for _ in range(2):
        with torch.no_grad():
            ref = agent.actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        got = agent.act(obs)
        assert got.dtype == np.float64 and got.shape == (16, 5)
        assert np.max(np.abs(got - ref)) < 1e-6
        agent.update(fixed_batch(64))   # in-place parameter updates must show in the next act()
    other = DDPGAgent(TrainConfig(), np.linspace(-1, 1, 12), np.full(12, 2.0))
    other.act(obs)
    other.load_state_dict(agent.state_dict())
    assert np.array_equal(other.act(obs), agent.act(obs))
