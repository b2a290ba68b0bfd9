"""DDPG update step (paper section 3; Lillicrap et al. 2016) and its TD3 variant (Fujimoto et al. 2018).

One gradient step on a minibatch, MATLAB ``rlDDPGAgent`` conventions (docs/spec.md section 5, table 5):

- critic: minimise ``L = 1/(2M) sum (y - Q(s, a))^2`` with ``y = r + gamma (1 - done) Q'(s', mu'(s'))``
  (``done`` is a true termination only: a time-limit truncation bootstraps);
- actor: maximise ``1/M sum Q(s, mu(s))``;
- targets: ``theta' <- (1 - tau) theta' + tau theta`` after every step (tau = 1e-3);
- Adam (eps 1e-8) with L2 regularisation 1e-5 on the weights only (MATLAB's default ``BiasL2Factor``
  is 0), added to the gradient as MATLAB's L2 factor does.

``actor_warmup`` > 0: the first ``actor_warmup`` steps train the critic(s) only (and the targets stay
put), so that an actor warm-started at good gains (``initial_action``) is not moved by an untrained
critic.

``actor_anchor`` > 0: the actor minimises ``-Q / mean|Q| + actor_anchor * mean (mu(s) - n0)^2`` instead,
the TD3+BC form (Fujimoto and Gu 2021, whose alpha = 2.5 is ``actor_anchor`` = 0.4) with the warm start
``n0`` (``initial_action``, else 0) in place of the data's action: a trust region around the start that
does not depend on the scale of the rewards.

``actor_smoothness`` > 0: the actor's loss (scaled as ``actor_anchor``'s) adds
``actor_smoothness * mean (mu(s) - mu(s'))^2`` over the minibatch's transitions, the temporal
smoothness term of CAPS (Mysore et al. 2021, "Regularizing action policies for smooth control with
reinforcement learning"; docs/training_speed.md): it discourages gains that jump between the corners of
the action box from one agent step to the next, which a ReLU critic (piecewise linear in the action)
otherwise rewards.

TD3 (``algorithm = "td3"``): twin critics with the minimum target, target-policy smoothing noise
(``target_noise`` clipped to ``target_noise_clip``) and the actor and targets updated every
``policy_delay`` critic steps.

Two implementations of the same step (``learner``): ``"fused"`` (default) writes the backward passes out
by hand into preallocated buffers (:mod:`quadgen.rl.fused`, docs/training_speed.md), ``"autograd"`` is
torch's autograd on the modules (the step of before, kept for comparison and as the reference the fused
step is tested against).  Both work on the networks and optimisers of
:class:`~quadgen.rl.learner_nets.LearnerNets`, which the agent is.  :meth:`DDPGAgent.update_tensors` takes
the minibatch as tensors (views of the replay buffer's torch storage) and returns the losses as 0-d
tensors, so no step waits on the host.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from quadgen.rl.config import TrainConfig
from quadgen.rl.fused import FusedStep
from quadgen.rl.learner_nets import LearnerNets
from quadgen.rl.networks import ACT_DIM, actor_forward_numpy

if TYPE_CHECKING:
    import torch


def _check_shapes(expected: dict[str, Any], got: dict[str, Any], what: str) -> None:
    """Refuse a state dict whose tensor names or shapes differ from this network's (clear message)."""
    import torch

    if set(expected) != set(got):
        raise ValueError(f"{what}: keys differ (expected {sorted(expected)}, got {sorted(got)})")
    for key, value in expected.items():
        other = got[key]
        if not isinstance(other, torch.Tensor) or other.shape != value.shape:
            shape = tuple(other.shape) if isinstance(other, torch.Tensor) else type(other).__name__
            raise ValueError(f"{what}: '{key}' has shape {shape}, this network needs {tuple(value.shape)}")


class DDPGAgent(LearnerNets):
    """Actor, critic(s), their targets and optimisers (:class:`~quadgen.rl.learner_nets.LearnerNets`);
    ``update`` is one gradient step."""

    def __init__(
        self,
        cfg: TrainConfig,
        obs_mean: Sequence[float] | np.ndarray,
        obs_scale: Sequence[float] | np.ndarray,
        act_dim: int = ACT_DIM,
    ) -> None:
        super().__init__(cfg, obs_mean, obs_scale, act_dim)
        self._views: dict[str, np.ndarray] = {}
        self._views_key: tuple[int, ...] = ()
        self._fused = FusedStep(self) if cfg.learner == "fused" else None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action mu(s) in [-1, 1] for a batch of observations (float64 out).

        On the CPU this runs the numpy forward on zero-copy views of the actor's parameters (they are
        updated in place by Adam and ``load_state_dict``): for a few dozen vehicles that is about twice
        as fast as torch's eager forward, whose per-op overhead dominates at this size.
        """
        if self.device.type != "cpu":
            import torch

            with torch.no_grad():
                obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
                return self.actor(obs_t).cpu().numpy().astype(np.float64)
        tensors = self.actor.export_tensors()
        key = tuple(t.data_ptr() for t in tensors.values())
        if key != self._views_key:
            self._views = {k: t.detach().numpy() for k, t in tensors.items()}
            self._views_key = key
        return actor_forward_numpy(self._views, obs).astype(np.float64)

    def _tensors(self, batch: dict[str, np.ndarray]) -> tuple[torch.Tensor, ...]:
        import torch

        f = lambda a: torch.as_tensor(a, dtype=torch.float32, device=self.device)  # noqa: E731
        return (f(batch["obs"]), f(batch["act"]), f(batch["rew"]).unsqueeze(1),
                f(batch["next_obs"]), f(batch["done"]).unsqueeze(1))

    def update(self, batch: dict[str, np.ndarray]) -> tuple[float, float | None]:
        """One critic step (and, every ``policy_delay`` steps for TD3, an actor and target step).

        ``batch``: numpy arrays as :meth:`ReplayBuffer.sample` returns them (copied to tensors here).
        Returns ``(critic_loss, actor_loss)``; ``actor_loss`` is None when the actor was not updated.
        """
        critic_loss, actor_loss = self.update_tensors(*self._tensors(batch))
        return critic_loss.item(), None if actor_loss is None else actor_loss.item()

    def update_tensors(self, obs: torch.Tensor, act: torch.Tensor, rew: torch.Tensor, next_obs: torch.Tensor,
                       done: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """:meth:`update` on float32 tensors of the agent's device (``rew``, ``done`` of shape ``(M, 1)``).

        Returns the losses as detached 0-d tensors (read them when they are logged, not every step).
        """
        if self.cfg.lr_decay_updates:
            self._anneal()
        if self._fused is not None:
            return self._fused.update(obs, act, rew, next_obs, done)
        return self._autograd_update(obs, act, rew, next_obs, done)

    def _autograd_update(self, obs: torch.Tensor, act: torch.Tensor, rew: torch.Tensor, next_obs: torch.Tensor,
                         done: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The step by torch autograd on the modules (``learner = "autograd"``)."""
        import torch

        cfg = self.cfg
        with torch.no_grad():
            next_act = self.actor_target(next_obs)
            if self.td3:
                smoothing = (torch.randn_like(next_act) * cfg.target_noise).clamp(
                    -cfg.target_noise_clip, cfg.target_noise_clip)
                next_act = (next_act + smoothing).clamp(-1.0, 1.0)
            q_next = self.critic_targets[0](next_obs, next_act)
            for target in self.critic_targets[1:]:
                q_next = torch.minimum(q_next, target(next_obs, next_act))
            y = rew + cfg.gamma * (1.0 - done) * q_next

        critic_loss = sum(0.5 * (critic(obs, act) - y).pow(2).mean() for critic in self.critics)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.n_updates += 1

        actor_loss = None
        warm = self.n_updates > cfg.actor_warmup  # critic-only steps first (a warm-started actor)
        if warm and (not self.td3 or self.n_updates % cfg.policy_delay == 0):
            smooth = cfg.actor_smoothness > 0
            if smooth:  # one pass over [s; s'] for CAPS' temporal term
                m = obs.shape[0]
                mu_both = self.actor(torch.cat([obs, next_obs]))
                mu, mu_next = mu_both[:m], mu_both[m:]
            else:
                mu = self.actor(obs)
            q = self.critics[0](obs, mu)
            if cfg.actor_anchor > 0 or smooth:  # -Q / mean|Q| (TD3+BC's scale) + the regularisers
                loss = -q.mean() / q.abs().mean().detach().clamp_min(1e-6)
                if cfg.actor_anchor > 0:  # TD3+BC-style trust region: anchor * ||mu - n0||^2 (per dimension)
                    loss = loss + cfg.actor_anchor * (mu - self.anchor).pow(2).mean()
                if smooth:  # CAPS temporal smoothness: lambda_T * ||mu(s) - mu(s')||^2 (per dimension)
                    loss = loss + cfg.actor_smoothness * (mu - mu_next).pow(2).mean()
            else:
                loss = -q.mean()
            self.actor_opt.zero_grad(set_to_none=True)
            loss.backward(inputs=self._actor_params)  # no gradient into the critic's weights
            self.actor_opt.step()
            self.soft_update()
            actor_loss = loss.detach()
        return critic_loss.detach(), actor_loss

    def _anneal(self) -> None:
        """``lr_decay_updates``: each rate at ``max(lr_decay_final, 1 - n / lr_decay_updates)`` of its value."""
        cfg = self.cfg
        frac = max(cfg.lr_decay_final, 1.0 - self.n_updates / cfg.lr_decay_updates)
        for opt, lr in ((self.actor_opt, cfg.actor_lr), (self.critic_opt, cfg.critic_lr)):
            for group in opt.param_groups:
                group["lr"] = lr * frac

    def state_dict(self) -> dict[str, Any]:
        """Networks, targets, optimiser states and the update counter."""
        return {
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critics": self.critics.state_dict(),
            "critic_targets": self.critic_targets.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output; ValueError naming the part whose names or shapes differ."""
        modules = {
            "actor": self.actor, "actor_target": self.actor_target,
            "critics": self.critics, "critic_targets": self.critic_targets,
        }
        for name, module in modules.items():
            _check_shapes(module.state_dict(), state[name], name)
        for name, module in modules.items():
            module.load_state_dict(state[name])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        if self._fused is not None:
            self._fused.reset()
        self.n_updates = int(state["n_updates"])
