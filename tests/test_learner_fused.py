"""The hand-written gradient step (quadgen/rl/fused.py) against torch autograd on the same minibatches."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from quadgen.rl import DDPGAgent, ReplayBuffer, TrainConfig


def filled_buffer(obs_dim: int, n: int = 3000, seed: int = 1) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(5000, obs_dim, 5)
    buf.add(rng.normal(size=(n, obs_dim)), rng.uniform(-1, 1, (n, 5)), rng.normal(size=n),
            rng.normal(size=(n, obs_dim)), rng.random(n) < 0.05)
    return buf


def run(learner: str, obs_dim: int, steps: int, **kw: Any) -> tuple[DDPGAgent, list[tuple[float, float | None]]]:
    """``steps`` updates of a fresh agent (seed 0) on minibatches drawn from one fixed buffer (seed 0)."""
    torch.manual_seed(0)
    cfg = TrainConfig(batch_size=128, learner=learner, **kw)
    agent = DDPGAgent(cfg, np.linspace(-1, 1, obs_dim), np.full(obs_dim, 0.7))
    buf, rng = filled_buffer(obs_dim), np.random.default_rng(0)
    losses = []
    for _ in range(steps):
        b = buf.sample_tensors(cfg.batch_size, rng)
        c, a = agent.update_tensors(b["obs"], b["act"], b["rew"], b["next_obs"], b["done"])
        losses.append((c.item(), None if a is None else a.item()))
    return agent, losses


def tensors(agent: DDPGAgent) -> list[torch.Tensor]:
    nets = (agent.actor, agent.critics, agent.actor_target, agent.critic_targets)
    return [t for net in nets for t in net.state_dict().values()]


@pytest.mark.parametrize(("kw", "obs_dim"), [
    ({}, 12),
    ({"algorithm": "td3"}, 12),
    ({"actor_warmup": 3}, 12),
    ({"critic_hidden": 48}, 12),
    ({}, 7),                      # another observation kind: the learner takes the size from the env
    ({"algorithm": "td3", "policy_delay": 3}, 17),
])
def test_fused_step_is_the_autograd_step(kw: dict[str, Any], obs_dim: int) -> None:
    """Same networks, same minibatches: the parameters, targets, optimiser moments and losses agree
    (bitwise here, float32 rounding allowed) after 25 steps, the actor-loss schedule included."""
    ref, ref_losses = run("autograd", obs_dim, 25, **kw)
    got, got_losses = run("fused", obs_dim, 25, **kw)
    assert [a is None for _, a in got_losses] == [a is None for _, a in ref_losses]
    assert np.allclose([c for c, _ in got_losses], [c for c, _ in ref_losses], rtol=1e-5, atol=1e-7)
    for a, b in zip(tensors(got), tensors(ref), strict=True):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-7)
    for opt in ("actor_opt", "critic_opt"):
        sa, sb = getattr(got, opt).state_dict()["state"], getattr(ref, opt).state_dict()["state"]
        assert sa.keys() == sb.keys()
        for k in sa:
            assert torch.allclose(sa[k]["exp_avg"], sb[k]["exp_avg"], rtol=1e-4, atol=1e-9)
    assert got.n_updates == ref.n_updates == 25


def test_fused_anchored_actor_loss_matches_autograd() -> None:
    """actor_anchor's -Q/mean|Q| + anchor ||mu - n0||^2 by hand (the scale is a constant, as detach())."""
    kw = {"actor_anchor": 0.4, "initial_action": [0.5, 0.2, -0.3, 0.9, 0.0], "actor_lr": 1e-2}
    ref, ref_losses = run("autograd", 12, 20, **kw)
    got, got_losses = run("fused", 12, 20, **kw)
    assert np.allclose([a for _, a in got_losses], [a for _, a in ref_losses], rtol=1e-4)
    for a, b in zip(tensors(got), tensors(ref), strict=True):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("kw", [
    {"actor_smoothness": 0.5},
    {"actor_smoothness": 0.2, "algorithm": "td3"},
    {"actor_smoothness": 0.3, "actor_anchor": 0.4, "initial_action": [0.5, 0.2, -0.3, 0.9, 0.0]},
])
def test_fused_smoothness_term_matches_autograd(kw: dict[str, Any]) -> None:
    """actor_smoothness's lambda ||mu(s) - mu(s')||^2 by hand (the actor on [s; s'], gradient into both).

    At table 5's learning rate the two agree to float32 rounding after 20 steps (about 3e-8 here); at
    1e-2 Adam amplifies the rounding of near-zero gradients into whole steps, so that is not compared."""
    ref, ref_losses = run("autograd", 12, 20, **kw)
    got, got_losses = run("fused", 12, 20, **kw)
    assert [a is None for _, a in got_losses] == [a is None for _, a in ref_losses]
    assert np.allclose([a for _, a in got_losses if a is not None], [a for _, a in ref_losses if a is not None],
                       rtol=1e-5)
    for a, b in zip(tensors(got), tensors(ref), strict=True):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-7)


def test_smoothness_term_changes_the_step_and_pulls_mu_s_and_mu_next_together() -> None:
    """Not a no-op: with a large lambda, steps on a fixed minibatch shrink ||mu(s) - mu(s')|| more than
    the plain step does, and the first step differs from the plain one."""
    buf, rng = filled_buffer(12), np.random.default_rng(0)
    b = {k: v.clone() for k, v in buf.sample_tensors(256, rng).items()}

    def gap_after(lam: float, steps: int) -> tuple[float, list[torch.Tensor]]:
        torch.manual_seed(0)
        agent = DDPGAgent(TrainConfig(batch_size=256, actor_lr=1e-2, actor_final_init=0.5, actor_smoothness=lam),
                          np.zeros(12), np.ones(12))
        for _ in range(steps):
            agent.update_tensors(b["obs"], b["act"], b["rew"], b["next_obs"], b["done"])
        with torch.no_grad():
            gap = (agent.actor(b["obs"]) - agent.actor(b["next_obs"])).pow(2).mean().item()
        return gap, [p.detach().clone() for p in agent.actor.parameters()]

    plain1, smooth1 = gap_after(0.0, 1)[1], gap_after(50.0, 1)[1]
    assert any(not torch.equal(p, q) for p, q in zip(plain1, smooth1, strict=True))
    assert gap_after(50.0, 40)[0] < 0.5 * gap_after(0.0, 40)[0]


def test_fused_step_moves_the_networks_and_fits_a_fixed_batch() -> None:
    """Not a no-op: the critic loss on one repeated minibatch falls, the actor climbs Q."""
    torch.manual_seed(0)
    agent = DDPGAgent(TrainConfig(batch_size=256), np.zeros(12), np.ones(12))
    buf, rng = filled_buffer(12), np.random.default_rng(0)
    b = {k: v.clone() for k, v in buf.sample_tensors(256, rng).items()}
    before = [p.clone() for p in agent.actor.parameters()]
    losses = [agent.update_tensors(b["obs"], b["act"], b["rew"], b["next_obs"], b["done"]) for _ in range(60)]
    critic = [c.item() for c, _ in losses]
    assert np.mean(critic[-5:]) < 0.5 * np.mean(critic[:5])
    assert losses[-1][1].item() < losses[0][1].item()  # -Q of the actor falls
    assert all(not torch.equal(p, q) for p, q in zip(agent.actor.parameters(), before, strict=True))


def test_update_with_numpy_batch_returns_floats_on_both_learners() -> None:
    """The numpy API of before (agent.update(batch dict)) stays, for either learner."""
    buf, rng = filled_buffer(12), np.random.default_rng(0)
    batch = buf.sample(64, rng)
    for learner in ("fused", "autograd"):
        torch.manual_seed(0)
        c, a = DDPGAgent(TrainConfig(learner=learner), np.zeros(12), np.ones(12)).update(batch)
        assert isinstance(c, float) and isinstance(a, float) and np.isfinite(c)


def test_learner_key_is_validated() -> None:
    from quadgen.rl.config import ConfigError

    with pytest.raises(ConfigError, match="learner"):
        TrainConfig(learner="jax")
    with pytest.raises(ConfigError, match="critic_hidden"):
        TrainConfig(critic_hidden=0)
    with pytest.raises(ConfigError, match="overlap_env"):
        TrainConfig(overlap_env="yes")  # type: ignore[arg-type]


@pytest.mark.parametrize("learner", ["fused", "autograd"])
def test_learning_rates_anneal_linearly_to_the_floor(learner: str) -> None:
    """lr_decay_updates: step n runs at max(final, 1 - n / N) of each rate; 0 keeps table 5's constant rates."""
    agent, _ = run(learner, 12, 5, lr_decay_updates=10, lr_decay_final=0.2, actor_lr=1e-3, critic_lr=2e-3)
    assert agent.actor_opt.param_groups[0]["lr"] == pytest.approx(1e-3 * (1 - 4 / 10))  # the 5th step (n = 4)
    assert agent.critic_opt.param_groups[1]["lr"] == pytest.approx(2e-3 * 0.6)
    agent, _ = run(learner, 12, 15, lr_decay_updates=10, lr_decay_final=0.2)
    assert agent.actor_opt.param_groups[0]["lr"] == pytest.approx(1e-3 * 0.2)
    constant, _ = run(learner, 12, 15)
    assert constant.actor_opt.param_groups[0]["lr"] == 1e-3
