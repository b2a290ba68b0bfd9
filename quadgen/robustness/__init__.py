"""The robustness matrix: conditions x trajectories x vehicle mismatch, manual vs static vs an agent.

- :mod:`quadgen.robustness.matrix`: what the matrix holds (conditions are shipped scenario files,
  trajectories named ones, mismatches plant-parameter factors) and its seeds;
- :mod:`quadgen.robustness.runner`: the batched flights (one per condition, trajectory and gain setting,
  every mismatch and seed of the group in it) and the per-seed RMSE of ||e_eta||;
- :mod:`quadgen.robustness.report`: the per-cell paired comparison, the JSON and the heat map;
- :mod:`quadgen.robustness.progress`: the record written after every group (partial until the last)
  and read back by ``--resume``;
- :mod:`quadgen.robustness.robustness_cli`: ``quadgen robustness``.

Definitions: docs/robustness.md.
"""
