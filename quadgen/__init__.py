"""quadgen: one symbolic quadrotor model -> a batched simulator, embedded C and DDPG gain tuning for PX4.

The gymnasium environment ``quadgen/GainTuning-v0`` (the single-vehicle
:class:`quadgen.sim.learning.env.GainTuningEnv`; keyword arguments of ``make`` go to its constructor) is
registered by :func:`register_envs`, which runs

- when ``import quadgen`` finds gymnasium already imported: ``gymnasium.make("quadgen:quadgen/GainTuning-v0")``
  (gymnasium's "module:id" form imports ``quadgen`` first), or ``import gymnasium`` before ``import quadgen``;
- when the environments are first built (:mod:`quadgen.sim.learning.env`), or when called.

Importing ``quadgen`` itself imports no gymnasium, so that every ``quadgen`` command starts without it.
"""

from __future__ import annotations

import sys

__all__ = ["ENV_ID", "register_envs"]

#: The gymnasium id of the gain-tuning task (section 3 of the paper; one vehicle, 900 agent steps).
ENV_ID = "quadgen/GainTuning-v0"


def register_envs() -> None:
    """Register :data:`ENV_ID` with gymnasium (idempotent; nothing of quadgen is imported until ``make``)."""
    # the registration module alone: all that registering needs
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point="quadgen.sim.learning.env:GainTuningEnv")


if "gymnasium" in sys.modules:
    register_envs()
