"""Actor and critic networks of the gain-tuning agent (docs/spec.md section 5, paper section 3 and eqs 24-25).

The actor is the network that is deployed on the vehicle, so its shape and its observation scaling are
a contract (``docs/CONTRACTS.md``): obs (12) -> ``(obs - obs_mean) * obs_scale`` -> Linear(12, 128) ->
tanh -> Linear(128, 128) -> tanh -> Linear(128, 5) -> tanh.  The scaling is a pair of fixed buffers
passed at construction, never learned, and :meth:`Actor.export_arrays` hands everything the C code
needs to ``quadgen/deploy``.  The deployed C applies the same layers and clips to [-1, 1] (eq 25: the
paper's clipped output layer, [Q, N] = [-1, 1]); tanh already lies inside that interval.

The critic follows MATLAB's default DDPG critic (ReLU hidden layers, two of 128 per docs/spec.md section 5) on
the concatenation of the normalised observation and the action.

torch is imported when a network is first made (``Actor``, ``Critic``: defined then, PEP 562, by
:func:`quadgen.io.lazy.lazy_attributes`), not when this module is imported, so that the commands which never
touch a network start without it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

# The reference forward pass of the exported arrays (what the deployed C computes), defined once with
# the deployed actor's arrays.
from quadgen.codegen.actor_arrays import actor_forward_numpy as actor_forward_numpy
from quadgen.io.lazy import lazy_attributes

#: Hidden width of both networks (docs/spec.md section 5: 12 -> 128 -> 128 -> 5).
HIDDEN = 128
#: Action dimension: the five normalised gain weights n of eq (22).
ACT_DIM = 5
#: Largest |n0| of a warm start: tanh'(atanh(0.99)) = 0.02 (Adam rescales it), so the actor can leave a box corner.
INITIAL_ACTION_MAX = 0.99

ArrayLike = Sequence[float] | np.ndarray

if TYPE_CHECKING:
    import torch

#: The torch classes of this module, defined on first use (:func:`_torch_classes`, through ``__getattr__``).
LAZY_CLASSES = ("Actor", "Critic")


def _buffer(values: Sequence[float] | np.ndarray | torch.Tensor, name: str) -> torch.Tensor:
    import torch

    t = torch.as_tensor(np.asarray(values, dtype=np.float32).copy())
    if t.ndim != 1 or t.numel() == 0:
        raise ValueError(f"{name} must be a non-empty 1-D vector, got shape {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise ValueError(f"{name} must be finite, got {t.tolist()}")
    return t


def _torch_classes() -> dict[str, type]:
    """Define the networks (``torch.nn.Module`` subclasses): imports torch, once, when one is first used.

    :func:`~quadgen.io.lazy.lazy_attributes` names and places them as if written at the top of this module
    (``__module__``, ``__qualname__``), so pickling, ``repr`` and ``isinstance`` see
    ``quadgen.rl.networks.Actor``.
    """
    import torch
    from torch import nn

    class _Normalised(nn.Module):
        """Base holding the fixed observation scaling ``(obs - obs_mean) * obs_scale``."""

        obs_mean: torch.Tensor
        obs_scale: torch.Tensor

        def __init__(self, obs_mean: ArrayLike, obs_scale: ArrayLike) -> None:
            super().__init__()
            mean, scale = _buffer(obs_mean, "obs_mean"), _buffer(obs_scale, "obs_scale")
            if mean.shape != scale.shape:
                raise ValueError(f"obs_mean {tuple(mean.shape)} and obs_scale {tuple(scale.shape)} differ")
            self.register_buffer("obs_mean", mean)
            self.register_buffer("obs_scale", scale)

        @property
        def obs_dim(self) -> int:
            """Length of the observation vector."""
            return int(self.obs_mean.numel())

        def normalise(self, obs: torch.Tensor) -> torch.Tensor:
            """The fixed affine observation scaling that is part of the deployed actor (docs/spec.md section 5)."""
            return (obs - self.obs_mean) * self.obs_scale


    class Actor(_Normalised):
        """Deterministic policy mu(s) in [-1, 1]^5 (paper figure "actor", eqs 24-25; CONTRACTS.md).

        ``final_init`` > 0 draws the last layer's weights and biases from U(-final_init, final_init)
        (DDPG paper, Lillicrap et al. 2016, section 7: 3e-3) so the initial actions are close to 0, which is
        the manual gains under eq (22).  0 keeps PyTorch's default initialisation.

        ``initial_action`` (a warm start, e.g. the static-optimal gains of ``quadgen optimize-gains``) sets
        the last layer's biases to ``atanh(n0)`` so that the initial policy is ``n0`` everywhere, up to the
        small ``final_init`` weights.  ``n0`` is clipped to +-INITIAL_ACTION_MAX first: at a box corner
        (|n| = 1) the tanh would be saturated and the actor could never move away from it.
        """

        def __init__(
            self,
            obs_mean: Sequence[float] | np.ndarray,
            obs_scale: Sequence[float] | np.ndarray,
            act_dim: int = ACT_DIM,
            hidden: int = HIDDEN,
            final_init: float = 3e-3,
            initial_action: Sequence[float] | np.ndarray | None = None,
        ) -> None:
            super().__init__(obs_mean, obs_scale)
            self.fc1 = nn.Linear(self.obs_dim, hidden)
            self.fc2 = nn.Linear(hidden, hidden)
            self.fc3 = nn.Linear(hidden, act_dim)
            if final_init > 0:
                nn.init.uniform_(self.fc3.weight, -final_init, final_init)
                nn.init.uniform_(self.fc3.bias, -final_init, final_init)
            if initial_action is not None and len(initial_action) > 0:
                n0 = np.asarray(initial_action, dtype=np.float64).reshape(-1)
                if n0.shape != (act_dim,) or not np.all(np.isfinite(n0)):
                    raise ValueError(f"initial_action must be {act_dim} finite numbers, got {initial_action!r}")
                n0 = np.clip(n0, -INITIAL_ACTION_MAX, INITIAL_ACTION_MAX)
                with torch.no_grad():
                    self.fc3.bias.copy_(torch.as_tensor(np.arctanh(n0), dtype=self.fc3.bias.dtype))

        @property
        def act_dim(self) -> int:
            """Length of the action vector."""
            return int(self.fc3.out_features)

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            """Action for a batch of observations ``(B, obs_dim) -> (B, act_dim)``."""
            h = torch.tanh(self.fc1(self.normalise(obs)))
            h = torch.tanh(self.fc2(h))
            return torch.tanh(self.fc3(h))

        def export_arrays(self) -> dict[str, np.ndarray]:
            """Everything the deployed actor needs, as float32 arrays (CONTRACTS.md, docs/spec.md section 5).

            Keys ``obs_mean (12,)``, ``obs_scale (12,)``, ``W1 (128, 12)``, ``b1 (128,)``, ``W2 (128, 128)``,
            ``b2 (128,)``, ``W3 (5, 128)``, ``b3 (5,)``; ``W @ x + b`` per layer (torch's ``Linear`` layout).
            """
            # copies: never the live weights
            return {k: np.array(v.detach().cpu().numpy(), dtype=np.float32, order="C", copy=True)
                    for k, v in self.export_tensors().items()}

        def export_tensors(self) -> dict[str, torch.Tensor]:
            """The tensors behind :meth:`export_arrays` (the live parameters and buffers, not copies)."""
            return {
                "obs_mean": self.obs_mean, "obs_scale": self.obs_scale,
                "W1": self.fc1.weight, "b1": self.fc1.bias,
                "W2": self.fc2.weight, "b2": self.fc2.bias,
                "W3": self.fc3.weight, "b3": self.fc3.bias,
            }


    class Critic(_Normalised):
        """Action value Q(s, a): [normalised obs, action] -> 128 -> ReLU -> 128 -> ReLU -> 1 (docs/spec.md
        section 5)."""

        def __init__(
            self,
            obs_mean: Sequence[float] | np.ndarray,
            obs_scale: Sequence[float] | np.ndarray,
            act_dim: int = ACT_DIM,
            hidden: int = HIDDEN,
        ) -> None:
            super().__init__(obs_mean, obs_scale)
            self.fc1 = nn.Linear(self.obs_dim + act_dim, hidden)
            self.fc2 = nn.Linear(hidden, hidden)
            self.fc3 = nn.Linear(hidden, 1)

        def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
            """Q value ``(B, 1)`` of a batch of observation-action pairs."""
            h = torch.relu(self.fc1(torch.cat([self.normalise(obs), act], dim=1)))
            h = torch.relu(self.fc2(h))
            return self.fc3(h)

    return {"_Normalised": _Normalised, "Actor": Actor, "Critic": Critic}


#: ``Actor`` and ``Critic`` (PEP 562): defined, with torch imported, on first access.
__getattr__ = lazy_attributes(__name__, LAZY_CLASSES, _torch_classes)
