"""DDPG / TD3 learner of the gain-tuning agent (docs/spec.md section 5): networks, buffer, noise, loop, checkpoints.

Importing the package does not import torch: the modules import it where they use it, and ``Actor`` and
``Critic`` (``torch.nn.Module`` subclasses, :mod:`quadgen.rl.networks`) are defined on first access.
"""

from typing import Any

from quadgen.rl import networks
from quadgen.rl.agent import DDPGAgent
from quadgen.rl.checkpoint import CheckpointError, load_actor, load_checkpoint, save_checkpoint
from quadgen.rl.config import ConfigError, TrainConfig, load_train_config, save_train_config
from quadgen.rl.networks import actor_forward_numpy
from quadgen.rl.noise import OUNoise
from quadgen.rl.replay import ReplayBuffer
from quadgen.rl.train import TrainResult, train

__all__ = [
    "Actor", "CheckpointError", "ConfigError", "Critic", "DDPGAgent", "OUNoise", "ReplayBuffer",
    "TrainConfig", "TrainResult", "actor_forward_numpy", "load_actor", "load_checkpoint", "load_train_config",
    "save_checkpoint", "save_train_config", "train",
]


def __getattr__(name: str) -> Any:
    """``Actor``, ``Critic``: the networks, defined (and torch imported) on first access."""
    if name in networks.LAZY_CLASSES:
        return getattr(networks, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
