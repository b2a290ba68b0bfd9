"""`quadgen sweep`: training seeds x scenarios x configs (x any config key, or an Optuna search) on Ray Tune.

- :mod:`quadgen.sweep.spec`: the sweep file's schema and its checks.
- :mod:`quadgen.sweep.plan`: grid expansion into self-contained trial specs.
- :mod:`quadgen.sweep.trial`: one trial (one `quadgen train` and the paper's table) and its Tune trainable.
- :mod:`quadgen.sweep.records`: the sweep folder (plan, records, atomic writes) that makes it resumable.
- :mod:`quadgen.sweep.summary`: the table per trial and per group (mean, standard error, wins vs static).
- :mod:`quadgen.sweep.runner`: Ray (local or a cluster) and Tune.
- :mod:`quadgen.sweep.sweep_cli`: the command line.

Ray is imported only when a sweep runs.  See docs/sweeps.md.
"""

from quadgen.sweep.plan import Plan, expand
from quadgen.sweep.spec import SweepError, SweepSpec, load_sweep

__all__ = ["Plan", "SweepError", "SweepSpec", "expand", "load_sweep"]
