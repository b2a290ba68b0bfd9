"""Which checkpoint becomes ``best.pt``: a paired comparison on the greedy selection flights.

The evaluator scores a deterministic actor on fixed seeded flights (higher is better, one score per
flight).  Off nominal the differences between checkpoints are of the order of the flight-to-flight
noise, and the best of twenty noisy scores is mostly luck (the winner's curse): measured on ``outdoor``
with 16 selection flights, four of six DDPG runs shipped a ``best.pt`` that was worse than the static
gains they had started from.  So a candidate replaces the incumbent only when its mean paired
improvement over the incumbent's flights is ``confidence`` standard errors above zero (a one-sided
paired t-test at that z).  ``confidence = 0`` is the plain rule: the higher mean score wins.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def improves(candidate: Sequence[float], incumbent: Sequence[float], incumbent_mean: float,
             confidence: float = 0.0) -> bool:
    """True when ``candidate`` (per-flight scores) beats the incumbent's.

    ``incumbent``: the incumbent's per-flight scores on the same flights (empty when there is none, or
    when it was scored by an evaluator that returned a single number); ``incumbent_mean``: its mean
    score (-inf when there is no incumbent).  Without paired scores, or with one flight, or with
    ``confidence = 0``, the higher mean wins.
    """
    cand = np.asarray(candidate, dtype=float).ravel()
    if cand.size == 0 or not np.all(np.isfinite(cand)):
        return False
    inc = np.asarray(incumbent, dtype=float).ravel()
    if confidence <= 0.0 or inc.size != cand.size or cand.size < 2 or not math.isfinite(incumbent_mean):
        return float(cand.mean()) > incumbent_mean
    d = cand - inc
    sem = float(d.std(ddof=1)) / math.sqrt(d.size)
    return float(d.mean()) > confidence * sem


__all__ = ["improves"]
