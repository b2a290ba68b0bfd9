"""Simulator, one subpackage per concern (docs/architecture.md):

- :mod:`~quadgen.sim.reference`: reference trajectories (the paper's circuit, the smooth families);
- :mod:`~quadgen.sim.conditions`: disturbance scenarios, plant and gain files, the user's inputs;
- :mod:`~quadgen.sim.engine`: the batched flight on a generated backend, episodes flown and logged;
- :mod:`~quadgen.sim.scoring`: metrics of ||e_eta|| (RMSE, eq 26 bins), figures, result folders;
- :mod:`~quadgen.sim.learning`: the gain-tuning environments, domain randomisation, rewards.

The command-line modules (``simulate_cli``, ``cli_options``) stay at this level.  Deliberately empty
of imports so that ``import quadgen.sim.reference.trajectories`` stays light.
"""
