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


def test_warm_start_actor_begins_at_initial_action_and_warmup_holds_it() -> None:
    """initial_action sets the policy everywhere (corners pulled in to +-0.99); actor_warmup freezes it."""
    torch.manual_seed(0)
    n0 = [-1.0, 0.9, 1.0, 0.5, 0.0]
    agent = DDPGAgent(TrainConfig(initial_action=n0, actor_warmup=3), np.zeros(12), np.ones(12))
    obs = np.random.default_rng(1).normal(size=(64, 12))
    expected = np.clip(n0, -0.99, 0.99)
    assert np.allclose(agent.act(obs), expected, atol=0.02)
    def params(module: torch.nn.Module) -> list[torch.Tensor]:
        return [p.detach().clone() for p in module.parameters()]

    actor0, target0 = params(agent.actor), params(agent.actor_target)
    batch = fixed_batch(64)
    assert [agent.update(batch)[1] is None for _ in range(3)] == [True, True, True]
    same = lambda a, b: all(torch.equal(x, y) for x, y in zip(a, b, strict=True))  # noqa: E731
    assert same(actor0, params(agent.actor)) and same(target0, params(agent.actor_target))
    assert agent.update(batch)[1] is not None  # warm-up over: the actor (and the targets) move
    assert not same(actor0, params(agent.actor)) and not same(target0, params(agent.actor_target))


def test_initial_action_of_wrong_length_is_refused() -> None:
    with pytest.raises(ValueError, match="initial_action must be 5 finite numbers"):
        DDPGAgent(TrainConfig(initial_action=[0.1, 0.2]), np.zeros(12), np.ones(12))


def test_actor_anchor_keeps_the_policy_near_the_warm_start() -> None:
    """The reward of fixed_batch grows as action 0 falls; the plain actor follows the critic to the box
    edge, the anchored one (TD3+BC form) stops near n0, the same amount whatever the reward scale."""
    n0 = [0.2, 0.0, 0.0, 0.0, 0.0]
    obs = np.random.default_rng(1).normal(size=(64, 12))
    moved = {}
    for anchor, scale in ((0.0, 1.0), (20.0, 1.0), (20.0, 100.0)):
        torch.manual_seed(0)
        agent = DDPGAgent(TrainConfig(initial_action=n0, batch_size=256, actor_lr=1e-2, actor_anchor=anchor),
                          np.zeros(12), np.ones(12))
        batch = fixed_batch()
        batch["rew"] = batch["rew"] * scale
        for _ in range(300):
            agent.update(batch)
        moved[(anchor, scale)] = float(np.abs(agent.act(obs)[:, 0] - n0[0]).mean())
    assert moved[(0.0, 1.0)] > 0.6
    assert moved[(20.0, 1.0)] < 0.3 * moved[(0.0, 1.0)]
    assert moved[(20.0, 100.0)] == pytest.approx(moved[(20.0, 1.0)], rel=0.3)


@pytest.mark.parametrize("kind", ["paper", "tracking"])
def test_the_training_actor_flies_its_own_observation(kind: str) -> None:
    """During training the greedy selection flights (best.pt) fly the actor on the observation it is
    trained on, as flights of its saved checkpoint do (a tracking actor once got the paper's state)."""
    from quadgen.model import load_params
    from quadgen.rl.batched_eval import greedy_rmse
    from quadgen.rl.training_task import greedy_evaluator
    from quadgen.sim.learning.env import GainTuningVecEnv

    params = load_params()
    env = GainTuningVecEnv(num_envs=1, scenario="nominal", params=params, backend="c", observation=kind)
    n_obs = env.single_observation_space.shape[0]
    torch.manual_seed(0)
    agent = DDPGAgent(TrainConfig(observation=kind, actor_final_init=0.5), np.zeros(n_obs), np.full(n_obs, 0.3))
    score = greedy_evaluator(params, "nominal", [0])(agent.actor)
    arrays = agent.actor.export_arrays()
    own = greedy_rmse([arrays], params, "nominal", [0], observation=kind)[0, 0]
    other = greedy_rmse([arrays], params, "nominal", [0],
                        observation="tracking" if kind == "paper" else "paper")[0, 0]
    assert -score[0] == pytest.approx(own, rel=1e-5)
    assert abs(own - other) > 1e-4 * own  # the kinds fly differently: the check can tell them apart
