"""What a DDPG / TD3 gradient step works on: the networks, their targets and optimisers, the counter.

Both implementations of the step take these: the autograd step of :class:`quadgen.rl.agent.DDPGAgent`
(a subclass) and the hand-written one of :mod:`quadgen.rl.fused`, which therefore needs nothing of the
agent (docs/architecture.md).  Built as MATLAB's ``rlDDPGAgent`` builds them (docs/spec.md section 5,
table 5; paper section 3):

- the actor and one critic (two for TD3, Fujimoto et al. 2018) of :mod:`quadgen.rl.networks`, and
  their targets, copies that follow by ``theta' <- (1 - tau) theta' + tau theta`` (:meth:`soft_update`);
- Adam (eps from the config) with the L2 factor on the weights only (MATLAB's ``BiasL2Factor`` is 0);
- ``anchor``: the untrained actor's action ``n0`` (``initial_action``, else 0), the centre of the
  ``actor_anchor`` trust region (TD3+BC, Fujimoto and Gu 2021);
- ``n_updates``: critic steps so far.

The networks are made in this order (actor, critics, then the copies), so that one torch seed gives the
same initial weights as before the split.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from quadgen.rl import networks
from quadgen.rl.config import TrainConfig
from quadgen.rl.networks import ACT_DIM

if TYPE_CHECKING:
    import torch
    from torch import nn

__all__ = ["LearnerNets"]


def _param_groups(modules: Iterable[nn.Module], l2: float) -> list[dict[str, Any]]:
    """Weights get the L2 factor, biases none (MATLAB WeightL2Factor 1, BiasL2Factor 0)."""
    params = [p for m in modules for p in m.parameters()]
    return [
        {"params": [p for p in params if p.ndim > 1], "weight_decay": l2},
        {"params": [p for p in params if p.ndim <= 1], "weight_decay": 0.0},
    ]


def _adam(groups: list[dict[str, Any]], lr: float, eps: float) -> torch.optim.Adam:
    """Adam, fused where this torch supports it on the parameters' device (a few % faster), else foreach."""
    import torch

    try:
        return torch.optim.Adam(groups, lr=lr, eps=eps, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(groups, lr=lr, eps=eps, foreach=True)


class LearnerNets:
    """Actor, critic(s), their targets and Adam optimisers on ``cfg.device`` (see the module docstring)."""

    def __init__(
        self,
        cfg: TrainConfig,
        obs_mean: Sequence[float] | np.ndarray,
        obs_scale: Sequence[float] | np.ndarray,
        act_dim: int = ACT_DIM,
    ) -> None:
        import torch
        from torch import nn

        self.cfg = cfg
        self.td3 = cfg.algorithm == "td3"
        self.device = torch.device(cfg.device)
        self.actor = networks.Actor(obs_mean, obs_scale, act_dim, final_init=cfg.actor_final_init,
                                    initial_action=cfg.initial_action or None).to(self.device)
        # What the actor is trained on: its greedy flights during training (best.pt's selection, the
        # evaluator) compute this observation kind, as flights of a loaded checkpoint do.
        self.actor.observation = getattr(cfg, "observation", "paper")
        n_critics = 2 if self.td3 else 1
        self.critics = nn.ModuleList(networks.Critic(obs_mean, obs_scale, act_dim, hidden=cfg.critic_hidden)
                                     for _ in range(n_critics))
        self.critics.to(self.device)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_targets = copy.deepcopy(self.critics).requires_grad_(False)
        self.actor_opt = _adam(_param_groups([self.actor], cfg.l2), cfg.actor_lr, cfg.adam_eps)
        self.critic_opt = _adam(_param_groups(self.critics, cfg.l2), cfg.critic_lr, cfg.adam_eps)
        self._actor_params = list(self.actor.parameters())
        self._online = self._actor_params + list(self.critics.parameters())
        self._targets = list(self.actor_target.parameters()) + list(self.critic_targets.parameters())
        with torch.no_grad():  # the anchor of actor_anchor: the untrained actor's action, n0 (or 0)
            self.anchor = torch.tanh(self.actor.fc3.bias).detach().clone()
        self.n_updates = 0

    def soft_update(self) -> None:
        """Target smoothing theta' <- theta' + tau (theta - theta') for actor and critic(s)."""
        import torch

        with torch.no_grad():
            torch._foreach_lerp_(self._targets, self._online, self.cfg.tau)
