"""Choice of best.pt: the paired, confidence-gated comparison of quadgen.rl.selection."""

from __future__ import annotations

import math

import numpy as np

from quadgen.rl.selection import improves


def test_plain_rule_is_the_higher_mean() -> None:
    assert improves([-1.0, -2.0], [], -math.inf)
    assert improves([-1.0, -2.0], [-1.0, -2.1], -1.55)
    assert not improves([-1.0, -2.0], [-1.0, -2.0], -1.5)      # a tie keeps the incumbent
    assert improves([-1.4], [-1.5], -1.5, confidence=3.0)      # one flight: no spread to test against


def test_a_lucky_mean_is_not_enough_with_confidence() -> None:
    """Better on average but by less than the paired spread: the incumbent stays."""
    rng = np.random.default_rng(0)
    inc = -1.0 - rng.random(16)
    noisy = inc + rng.normal(0.0, 0.05, 16)
    noisy += 0.01 - (noisy - inc).mean()                        # mean gain 0.01, spread 0.05/sqrt(16)
    assert improves(noisy, inc, float(inc.mean()), confidence=0.0)
    assert not improves(noisy, inc, float(inc.mean()), confidence=2.0)


def test_a_consistent_gain_passes_the_test() -> None:
    inc = -np.linspace(1.0, 2.0, 16)
    better = inc + 0.01 + 0.001 * np.sin(np.arange(16))        # every flight better by about 0.01
    assert improves(better, inc, float(inc.mean()), confidence=3.0)
    assert not improves(inc - 0.01, inc, float(inc.mean()), confidence=3.0)


def test_non_finite_scores_never_win() -> None:
    assert not improves([float("nan"), -1.0], [-2.0, -2.0], -2.0)
    assert not improves([], [], -math.inf)


def test_unpaired_incumbent_falls_back_to_the_mean() -> None:
    """A checkpoint from before per-flight scores, or a different number of flights: compare means."""
    assert improves([-1.0, -1.0, -1.0], [-2.0, -2.0], -2.0, confidence=5.0)
    assert not improves([-3.0, -3.0, -3.0], [-2.0, -2.0], -2.0, confidence=5.0)
