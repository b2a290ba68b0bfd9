"""Simulator: trajectories, disturbance scenarios, the batched environment.

Deliberately empty of imports so that ``import quadgen.sim.trajectories`` stays light; import the
submodules you need (``trajectories``, ``disturbances``, ``scenarios``, ...).
"""
