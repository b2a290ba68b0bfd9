"""Analysis: the closed loop linearised at trim points, its margins, and the stability certificate
over the agent's action box (python-control, cvxpy).

A flight's metrics and figures sit with the simulator (:mod:`quadgen.sim.scoring.metrics`,
:mod:`quadgen.sim.scoring.figures`).  No imports here: import the submodules you need.
"""
