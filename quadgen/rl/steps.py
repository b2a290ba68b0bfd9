"""The two halves of one iteration of the training loop (:mod:`quadgen.rl.train`): the gradient steps and
the vector-environment step, and how they share the machine's two cores (docs/training_speed.md).

:class:`GradientSteps` turns the ``updates_per_step`` credit into gradient steps on minibatches of the
replay buffer and keeps the losses as device tensors (read only when an episode is logged).  With
``learner = "fused"`` the minibatch is a set of views of the buffer's torch storage
(:meth:`~quadgen.rl.replay.ReplayBuffer.sample_tensors`); ``learner = "autograd"`` is the loop of before
(numpy minibatch copied to tensors, autograd step, losses read every step).

:class:`EnvSteps` runs ``env.step`` either inline or, with ``overlap_env``, in one worker thread while
the main thread takes the gradient steps.  The simulator (ctypes C calls, numpy) and torch's kernels
release the GIL, so the two share the two cores.  The schedule stays deterministic: the iteration's
gradient steps read the buffer as it was before the step being simulated (the transitions of that step
are stored after both halves are done), and the actions were computed before both began.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from quadgen.rl.agent import DDPGAgent
    from quadgen.rl.config import TrainConfig
    from quadgen.rl.replay import ReplayBuffer


class GradientSteps:
    """``updates_per_step`` gradient steps per vector-environment step (fractions accumulate)."""

    def __init__(self, agent: DDPGAgent, buffer: ReplayBuffer, cfg: TrainConfig, rng: np.random.Generator) -> None:
        import torch

        self.agent, self.buffer, self.cfg, self.rng = agent, buffer, cfg, rng
        self.fused = cfg.learner == "fused"
        self._critic = torch.zeros((), device=agent.device)
        self._actor = torch.zeros((), device=agent.device)
        self._n_critic = self._n_actor = 0

    def ready(self) -> bool:
        """True once the buffer holds ``learning_starts`` transitions (at least one minibatch)."""
        return len(self.buffer) >= self.cfg.effective_learning_starts

    def run(self, loop: Any) -> None:
        """Add this step's credit to ``loop.update_credit`` and take its whole gradient steps."""
        if not self.ready():
            return
        loop.update_credit += self.cfg.updates_per_step
        for _ in range(int(loop.update_credit)):
            self._step(loop)
        loop.update_credit -= int(loop.update_credit)

    def _step(self, loop: Any) -> None:
        if not self.fused:  # the loop of before: host minibatch, autograd, losses read every step
            critic_loss, actor_loss = self.agent.update(self.buffer.sample(self.cfg.batch_size, self.rng))
            loop.loss_sums[0] += critic_loss
            loop.loss_sums[1] += 1
            if actor_loss is not None:
                loop.loss_sums[2] += actor_loss
                loop.loss_sums[3] += 1
            return
        b = self.buffer.sample_tensors(self.cfg.batch_size, self.rng)
        critic_loss, actor_loss = self.agent.update_tensors(b["obs"], b["act"], b["rew"], b["next_obs"], b["done"])
        self._critic += critic_loss
        self._n_critic += 1
        if actor_loss is not None:
            self._actor += actor_loss
            self._n_actor += 1

    def flush(self, loop: Any) -> None:
        """Fold the device-side loss sums into ``loop.loss_sums`` (one host read; before logs and checkpoints)."""
        if self._n_critic:
            loop.loss_sums[0] += float(self._critic.item())
            loop.loss_sums[1] += self._n_critic
            self._critic.zero_()
            self._n_critic = 0
        if self._n_actor:
            loop.loss_sums[2] += float(self._actor.item())
            loop.loss_sums[3] += self._n_actor
            self._actor.zero_()
            self._n_actor = 0


class EnvSteps:
    """``env.step(actions)`` inline, or in a worker thread overlapping the caller's gradient steps."""

    def __init__(self, env: Any, overlap: bool) -> None:
        self.env = env
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="quadgen-env") if overlap else None
        self._pending: Future | None = None
        self._result: Any = None

    def begin(self, actions: np.ndarray) -> None:
        """Start the step (returns at once with overlap, else after the step)."""
        if self._pool is None:
            self._result = self.env.step(actions)
        else:
            self._pending = self._pool.submit(self.env.step, actions)

    def end(self) -> Any:
        """The step's ``(obs, reward, terminated, truncated, info)``; the worker's exception, if it raised."""
        if self._pending is not None:
            future, self._pending = self._pending, None
            return future.result()
        result, self._result = self._result, None
        return result

    def close(self) -> None:
        """Let a running step finish and stop the worker thread."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
