"""The DDPG / TD3 gradient step written out by hand: the same maths as :mod:`quadgen.rl.agent`'s autograd
step (paper section 3, docs/spec.md section 5, table 5), without autograd and without allocations.

It works on the networks and optimisers of a :class:`~quadgen.rl.learner_nets.LearnerNets` (the agent is
one), so it needs nothing of the agent, and imports torch where it runs (as the agent does), so that
importing it costs nothing.

For the networks of :mod:`quadgen.rl.networks` (actor: three tanh layers; critic: two ReLU layers and a
linear output on ``[normalised obs, action]``) the backward passes are short enough to write down:

- critic, ``L = 1/(2M) sum (q - y)^2``: ``dq = (q - y) / M``, then for each layer
  ``dW = dz^T h_in``, ``db = sum dz``, ``dh_in = dz W`` and through a ReLU ``dz = dh [h > 0]``;
- actor, ``L = -1/M sum Q(s, mu(s))`` (or the scaled form of ``actor_anchor`` / ``actor_smoothness``,
  whose smoothness term runs the actor on ``[s; s']`` and sends its gradient into both halves): the same chain
  through the (just updated) critic down to ``dL/dmu = dz1 W1[:, obs:]`` (the critic's weights get no
  gradient), then through the actor with ``tanh' = 1 - tanh^2``.

Every intermediate lives in buffers allocated once per batch size; the gradients are written straight
into the parameters' ``.grad`` tensors and the agent's own Adam optimisers (fused, with the L2 factor
on the weights only) take the step (their kernel called directly, :class:`_AdamStep`), so optimiser
states and checkpoints are those of the autograd path.
What the maths shares is computed once: the normalised observation columns of the critic input are
written by the critic step and read again by the actor step (only the action columns change).  The losses
are returned as 0-d tensors (no host synchronisation per step).

Matrix products differ from autograd's only in rounding (the order of a few float32 sums), which
``tests/test_learner_fused.py`` bounds against the autograd step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch
    from torch import nn

    from quadgen.rl.learner_nets import LearnerNets


class _Net:
    """The tensors of one network the step reads, looked up once (``nn.Module`` attribute access and
    ``.t()`` cost more per call than the small tensor operations they feed).  Parameters are updated in
    place (Adam, ``load_state_dict``, the target lerp), so these stay the live tensors."""

    def __init__(self, net: nn.Module) -> None:
        layers = (net.fc1, net.fc2, net.fc3)
        self.w = [layer.weight for layer in layers]
        self.wt = [w.t() for w in self.w]
        self.b = [layer.bias for layer in layers]
        self.gw = [w.grad for w in self.w]   # None for the targets (never back-propagated)
        self.gb = [b.grad for b in self.b]
        self.mean, self.scale = net.obs_mean, net.obs_scale


class _Buffers:
    """Scratch tensors of one batch size: activations, their gradients and the critic input."""

    def __init__(self, m: int, obs_dim: int, act_dim: int, actor_hidden: int, critic_hidden: int,
                 device: torch.device) -> None:
        import torch

        def z(*shape: int) -> torch.Tensor:
            return torch.empty(shape, device=device)

        self.m = m
        self.x_actor = z(m, obs_dim)                  # normalised obs of the actor
        self.xin = z(m, obs_dim + act_dim)            # critic input [normalised obs, action]
        self.xin_next = z(m, obs_dim + act_dim)       # target critic input [normalised next obs, mu'(s')]
        self.x_next_actor = z(m, obs_dim)
        self.a1, self.a2 = z(m, actor_hidden), z(m, actor_hidden)
        self.da1, self.da2 = z(m, actor_hidden), z(m, actor_hidden)
        self.mu, self.dmu = z(m, act_dim), z(m, act_dim)
        self.c1, self.c2 = z(m, critic_hidden), z(m, critic_hidden)
        self.dc1, self.dc2 = z(m, critic_hidden), z(m, critic_hidden)
        self.q, self.dq, self.y, self.q_next = z(m, 1), z(m, 1), z(m, 1), z(m, 1)
        # actor_smoothness: the actor's pass over [s; s'] (2m rows) and the difference mu(s) - mu(s')
        self.s_x, self.s_mu, self.s_dmu = z(2 * m, obs_dim), z(2 * m, act_dim), z(2 * m, act_dim)
        self.s_a1, self.s_a2 = z(2 * m, actor_hidden), z(2 * m, actor_hidden)
        self.s_da1, self.s_da2 = z(2 * m, actor_hidden), z(2 * m, actor_hidden)
        self.s_diff = z(m, act_dim)


class _AdamStep:
    """``optimizer.step()`` of a fused torch Adam without its per-call Python (about 0.2 ms a call here):
    the same kernel, ``torch._fused_adam_``, on the optimizer's own state, so its ``state_dict`` is
    unchanged.  The first call (no state yet) and a non-fused optimizer go through ``step()``."""

    def __init__(self, opt: torch.optim.Adam) -> None:
        self.opt = opt
        self._groups: list[tuple[dict, list[torch.Tensor], ...]] | None = None

    def reset(self) -> None:
        """Forget the cached state tensors (after ``load_state_dict`` replaced them)."""
        self._groups = None

    def __call__(self) -> None:
        import torch

        opt = self.opt
        if not opt.defaults.get("fused") or any(g["amsgrad"] or g["maximize"] for g in opt.param_groups):
            opt.step()
            return
        if self._groups is None:
            if any(p not in opt.state for g in opt.param_groups for p in g["params"]):
                opt.step()  # creates exp_avg, exp_avg_sq and step
                return
            self._groups = []
            for g in opt.param_groups:
                state = [opt.state[p] for p in g["params"]]
                self._groups.append((g, list(g["params"]), [p.grad for p in g["params"]],
                                     [s["exp_avg"] for s in state], [s["exp_avg_sq"] for s in state],
                                     [s["step"] for s in state]))
        for g, params, grads, exp_avg, exp_avg_sq, steps in self._groups:
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(params, grads, exp_avg, exp_avg_sq, [], steps, amsgrad=False, lr=g["lr"],
                               beta1=g["betas"][0], beta2=g["betas"][1], weight_decay=g["weight_decay"],
                               eps=g["eps"], maximize=False)


class FusedStep:
    """The hand-written update of a :class:`~quadgen.rl.learner_nets.LearnerNets` (a
    :class:`~quadgen.rl.agent.DDPGAgent`): its networks, optimisers and counter."""

    def __init__(self, nets: LearnerNets) -> None:
        import torch

        self.nets = nets
        for p in list(nets.actor.parameters()) + list(nets.critics.parameters()):
            p.grad = torch.zeros_like(p)  # written in place by every step (no zero_grad, no allocation)
        self._relu_grad = torch.ops.aten.threshold_backward.grad_input
        self._tanh_grad = torch.ops.aten.tanh_backward.grad_input
        self._buf: _Buffers | None = None
        self.actor_step, self.critic_step = _AdamStep(nets.actor_opt), _AdamStep(nets.critic_opt)
        self.actor, self.actor_target = _Net(nets.actor), _Net(nets.actor_target)
        self.critics = [_Net(c) for c in nets.critics]
        self.critic_targets = [_Net(c) for c in nets.critic_targets]
        self.n_obs = nets.actor.obs_dim

    def reset(self) -> None:
        """After the agent's optimisers loaded a state: drop the cached state tensors."""
        self.actor_step.reset()
        self.critic_step.reset()

    def _buffers(self, m: int) -> _Buffers:
        if self._buf is None or self._buf.m != m:
            a = self.nets
            self._buf = _Buffers(m, a.actor.obs_dim, a.actor.act_dim, a.actor.fc1.out_features,
                                 a.critics[0].fc1.out_features, a.device)
        return self._buf

    # -- forward passes ----------------------------------------------------------------------------
    @staticmethod
    def _actor_forward(actor: _Net, x: torch.Tensor, h1: torch.Tensor, h2: torch.Tensor,
                       out: torch.Tensor) -> torch.Tensor:
        """mu(s) of eqs (24)-(25) from the normalised observation, activations kept in ``h1``, ``h2``."""
        import torch

        b, wt = actor.b, actor.wt
        torch.addmm(b[0], x, wt[0], out=h1).tanh_()
        torch.addmm(b[1], h1, wt[1], out=h2).tanh_()
        return torch.addmm(b[2], h2, wt[2], out=out).tanh_()

    @staticmethod
    def _critic_forward(critic: _Net, xin: torch.Tensor, h1: torch.Tensor, h2: torch.Tensor,
                        out: torch.Tensor) -> torch.Tensor:
        """Q(s, a) from the critic input ``[normalised obs, a]``, activations kept in ``h1``, ``h2``."""
        import torch

        b, wt = critic.b, critic.wt
        torch.addmm(b[0], xin, wt[0], out=h1).relu_()
        torch.addmm(b[1], h1, wt[1], out=h2).relu_()
        return torch.addmm(b[2], h2, wt[2], out=out)

    @staticmethod
    def _normalise(net: _Net, obs: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        import torch

        return torch.sub(obs, net.mean, out=out).mul_(net.scale)

    # -- backward passes ---------------------------------------------------------------------------
    def _critic_backward(self, critic: _Net, b: _Buffers, dq: torch.Tensor, weights: bool) -> None:
        """Back-propagate ``dq`` through the critic whose activations are in ``b.c1``, ``b.c2``.

        ``weights``: write dL/dW, dL/db into the critic's ``.grad`` (the critic step); else only the
        input gradient ``b.dc1`` is left for the action gradient (the actor step)."""
        import torch

        _relu_grad = self._relu_grad
        w, gw, gb = critic.w, critic.gw, critic.gb
        torch.mm(dq, w[2], out=b.dc2)
        _relu_grad(b.dc2, b.c2, 0.0, grad_input=b.dc2)
        if weights:
            torch.mm(dq.t(), b.c2, out=gw[2])
            torch.sum(dq, 0, out=gb[2])
            torch.mm(b.dc2.t(), b.c1, out=gw[1])
            torch.sum(b.dc2, 0, out=gb[1])
        torch.mm(b.dc2, w[1], out=b.dc1)
        _relu_grad(b.dc1, b.c1, 0.0, grad_input=b.dc1)
        if weights:
            torch.mm(b.dc1.t(), b.xin, out=gw[0])
            torch.sum(b.dc1, 0, out=gb[0])

    def _actor_backward(self, x: torch.Tensor, a1: torch.Tensor, a2: torch.Tensor, mu: torch.Tensor,
                        dmu: torch.Tensor, da1: torch.Tensor, da2: torch.Tensor) -> None:
        """dL/dmu in ``dmu`` -> the actor's ``.grad`` (tanh' = 1 - tanh^2 per layer), for the actor's pass
        on the normalised observations ``x`` with activations ``a1``, ``a2``, ``mu``."""
        import torch

        _tanh_grad = self._tanh_grad
        w, gw, gb = self.actor.w, self.actor.gw, self.actor.gb
        _tanh_grad(dmu, mu, grad_input=dmu)
        torch.mm(dmu.t(), a2, out=gw[2])
        torch.sum(dmu, 0, out=gb[2])
        torch.mm(dmu, w[2], out=da2)
        _tanh_grad(da2, a2, grad_input=da2)
        torch.mm(da2.t(), a1, out=gw[1])
        torch.sum(da2, 0, out=gb[1])
        torch.mm(da2, w[1], out=da1)
        _tanh_grad(da1, a1, grad_input=da1)
        torch.mm(da1.t(), x, out=gw[0])
        torch.sum(da1, 0, out=gb[0])

    # -- the step ----------------------------------------------------------------------------------
    def target(self, next_obs: torch.Tensor, rew: torch.Tensor, done: torch.Tensor, b: _Buffers) -> torch.Tensor:
        """``y = r + gamma (1 - done) min_i Q'_i(s', mu'(s') [+ clipped noise for TD3])`` into ``b.y``."""
        import torch

        with torch.no_grad():
            a, cfg, n_obs = self.nets, self.nets.cfg, self.n_obs
            x_next = self._normalise(self.actor_target, next_obs, b.x_next_actor)
            next_act = b.xin_next[:, n_obs:]
            self._actor_forward(self.actor_target, x_next, b.a1, b.a2, b.mu)
            if a.td3:  # target-policy smoothing (the same torch RNG draw as the autograd step)
                smoothing = (torch.randn_like(b.mu) * cfg.target_noise).clamp_(-cfg.target_noise_clip,
                                                                              cfg.target_noise_clip)
                torch.add(b.mu, smoothing, out=next_act).clamp_(-1.0, 1.0)
            else:
                next_act.copy_(b.mu)
            for i, critic_t in enumerate(self.critic_targets):
                self._normalise(critic_t, next_obs, b.xin_next[:, :n_obs])
                q = self._critic_forward(critic_t, b.xin_next, b.c1, b.c2, b.q if i else b.q_next)
                if i:
                    torch.minimum(b.q_next, q, out=b.q_next)
            # y = r + gamma (1 - done) q'  (as  r + gamma q' - gamma done q')
            torch.mul(done, b.q_next, out=b.y).neg_().add_(b.q_next).mul_(cfg.gamma).add_(rew)
            return b.y

    def update(self, obs: torch.Tensor, act: torch.Tensor, rew: torch.Tensor, next_obs: torch.Tensor,
               done: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One critic step (and the actor and target step when due); ``rew``, ``done`` are ``(M, 1)``.

        Returns the critic loss and the actor loss (None when the actor did not move) as 0-d tensors.
        """
        import torch

        with torch.no_grad():
            a, cfg, n_obs = self.nets, self.nets.cfg, self.n_obs
            m = obs.shape[0]
            b = self._buffers(m)
            y = self.target(next_obs, rew, done, b)

            critic_loss = torch.zeros((), device=a.device)
            b.xin[:, n_obs:].copy_(act)
            for critic in self.critics:
                self._normalise(critic, obs, b.xin[:, :n_obs])
                q = self._critic_forward(critic, b.xin, b.c1, b.c2, b.q)
                torch.sub(q, y, out=b.dq)
                critic_loss += b.dq.square().mean() * 0.5
                b.dq.div_(m)
                self._critic_backward(critic, b, b.dq, weights=True)
            self.critic_step()
            a.n_updates += 1

            warm = a.n_updates > cfg.actor_warmup  # critic-only steps first (a warm-started actor)
            if not warm or (a.td3 and a.n_updates % cfg.policy_delay):
                return critic_loss, None
            critic = self.critics[0]
            smooth = cfg.actor_smoothness > 0
            if smooth:  # the actor on [s; s'] in one pass (agent.py's torch.cat)
                self._normalise(self.actor, obs, b.s_x[:m])
                self._normalise(self.actor, next_obs, b.s_x[m:])
                passes = (b.s_x, b.s_a1, b.s_a2, b.s_mu, b.s_dmu, b.s_da1, b.s_da2)
            else:
                self._normalise(self.actor, obs, b.x_actor)
                passes = (b.x_actor, b.a1, b.a2, b.mu, b.dmu, b.da1, b.da2)
            mu = self._actor_forward(self.actor, *passes[:4])[:m]
            dmu = passes[4][:m]
            if len(self.critics) > 1:  # the input columns hold the last twin's normalisation
                self._normalise(critic, obs, b.xin[:, :n_obs])
            b.xin[:, n_obs:].copy_(mu)
            q = self._critic_forward(critic, b.xin, b.c1, b.c2, b.q)
            w1_act = critic.w[0][:, n_obs:]
            if cfg.actor_anchor > 0 or smooth:  # -Q / mean|Q| + the regularisers (agent.py)
                scale = q.abs().mean().clamp_min(1e-6)
                actor_loss = -q.mean() / scale
                b.dq.fill_(-1.0 / m).div_(scale)
                self._critic_backward(critic, b, b.dq, weights=False)
                torch.mm(b.dc1, w1_act, out=dmu)
                if cfg.actor_anchor > 0:  # + anchor * mean (mu - n0)^2
                    dev = mu - a.anchor
                    actor_loss = actor_loss + cfg.actor_anchor * dev.square().mean()
                    dmu.add_(dev, alpha=2.0 * cfg.actor_anchor / dev.numel())
                if smooth:  # + lambda_T * mean (mu(s) - mu(s'))^2, whose gradient reaches both halves of the pass
                    diff = torch.sub(mu, passes[3][m:], out=b.s_diff)
                    actor_loss = actor_loss + cfg.actor_smoothness * diff.square().mean()
                    k = 2.0 * cfg.actor_smoothness / diff.numel()
                    dmu.add_(diff, alpha=k)
                    torch.mul(diff, -k, out=passes[4][m:])
            else:
                actor_loss = -q.mean()
                b.dq.fill_(-1.0 / m)
                self._critic_backward(critic, b, b.dq, weights=False)
                torch.mm(b.dc1, w1_act, out=dmu)
            self._actor_backward(*passes)
            self.actor_step()
            a.soft_update()
            return critic_loss, actor_loss
