"""Flight metrics (RMSE, eq 26 bins, reward sum), time-series files and figures."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from quadgen.model.reward import BIN_LOWER, BIN_REWARD, bin_index
from quadgen.sim.scoring import metrics
from quadgen.sim.scoring.metrics import FlightMetrics

PAPER_COUNTS = [28, 24, 41, 350, 143, 345]


def test_bins_match_reward_bin_index_at_every_edge():
    values = [0.0, 1e-9, 1.0, 10.0, np.inf, -np.inf]
    for edge in BIN_LOWER:
        values += [edge, np.nextafter(edge, 0.0), np.nextafter(edge, 1.0)]
    values += list(np.random.default_rng(0).uniform(0.0, 0.06, 500))
    values += list(10.0 ** np.random.default_rng(1).uniform(-6, 0, 500))
    e = np.array(values)
    np.testing.assert_array_equal(metrics.bin_indices(e), [bin_index(v) for v in values])
    # The edges as printed in eq (26).
    assert [int(metrics.bin_indices(v)) for v in (0.04, 0.01, 0.001, 0.0005, 0.0001)] == [0, 1, 2, 3, 5]
    assert int(metrics.bin_indices(0.00011)) == 4


def test_nan_counts_as_the_worst_bin():
    assert int(metrics.bin_indices(np.nan)) == 0
    np.testing.assert_array_equal(metrics.bin_counts([np.nan, 0.0]), [1, 0, 0, 0, 0, 1])


def test_paper_baseline_reward():
    """The paper prints -25*28 - 15*24 - 10*41 - 5*350 - 1*143 + 10*345 = 117, but the sum is 87
    (and the counts add up to 931, not the 900 agent steps of the 45 s flight)."""
    assert metrics.reward_from_counts(PAPER_COUNTS) == 87.0
    assert sum(c * r for c, r in zip(PAPER_COUNTS, BIN_REWARD, strict=True)) == 87.0
    assert sum(PAPER_COUNTS) == 931
    # A series with exactly those counts gives the same reward through every route.
    reps = [0.05, 0.02, 0.005, 0.0007, 0.0003, 0.00005]
    err = np.repeat(reps, PAPER_COUNTS)
    np.testing.assert_array_equal(metrics.bin_counts(err), PAPER_COUNTS)
    assert metrics.reward_sum(err) == 87.0
    assert metrics.step_rewards(err).sum() == 87.0


def test_rmse_max_and_batches():
    err = np.array([3.0, 4.0, 0.0, 0.0])
    assert metrics.rmse(err) == pytest.approx(2.5)
    assert metrics.max_err(err) == 4.0
    batch = np.stack([err, 2 * err, np.full(4, 1e-5)])
    np.testing.assert_allclose(metrics.rmse(batch), [2.5, 5.0, 1e-5])
    counts = metrics.bin_counts(batch)
    assert counts.shape == (3, 6) and np.all(counts.sum(axis=1) == 4)
    np.testing.assert_array_equal(counts[2], [0, 0, 0, 0, 0, 4])
    np.testing.assert_allclose(metrics.reward_sum(batch), [2 * -25 + 2 * 10, 2 * -25 + 2 * 10, 40])
    np.testing.assert_allclose(metrics.error_norm(np.array([[3.0, 4.0, 0.0], [0, 0, 1e-3]])), [5.0, 1e-3])
    with pytest.raises(ValueError, match="empty"):
        metrics.rmse([])


def test_flight_metrics_dict():
    err = np.repeat([0.05, 0.02, 0.005, 0.0007, 0.0003, 0.00005], PAPER_COUNTS)
    m = FlightMetrics.from_errors(err)
    assert m.bin_counts == tuple(PAPER_COUNTS) and m.reward_sum == 87.0 and m.n_steps == 931
    d = json.loads(json.dumps(m.to_dict()))
    assert d["bins"][">=0.04"] == 28 and d["bins"]["<=0.0001"] == 345
    assert d["rmse"] == pytest.approx(float(np.sqrt(np.mean(err**2))))


def test_write_timeseries_csv_atomic(tmp_path):
    path = tmp_path / "sub" / "flight.csv"
    t = np.arange(5) * 0.05
    err = np.array([0.1, 1e-3, 1 / 3, 2.0**-40, 0.0])
    metrics.write_timeseries_csv(path, {"t": t, "err": err, "step": np.arange(5)})
    back = metrics.read_timeseries_csv(path)
    assert list(back) == ["t", "err", "step"]
    np.testing.assert_array_equal(back["err"], err)             # exact round trip (17 digits)
    np.testing.assert_array_equal(back["step"], np.arange(5))
    # Replacing keeps no temporary behind; a failed write leaves the old file alone.
    metrics.write_timeseries_csv(path, {"t": t[:2], "err": err[:2]})
    with pytest.raises(ValueError, match="equal lengths"):
        metrics.write_timeseries_csv(path, {"t": t, "err": err[:3]})
    assert metrics.read_timeseries_csv(path)["t"].size == 2
    assert [p.name for p in path.parent.iterdir()] == ["flight.csv"]
    umask = os.umask(0o022)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask      # not mkstemp's 0o600


def test_figures_write_files(tmp_path):
    from quadgen.sim.reference.trajectories import get_trajectory
    from quadgen.sim.scoring import figures

    t, ref = get_trajectory("paper").sample(0.05)
    pos = ref[:, :3] + 0.05 * np.sin(t)[:, None]
    err = np.abs(np.sin(t)) * 1e-2
    err[0] = 0.0                                                 # zeros are fine on the log axis
    gains = np.tile([4.0, 2.0, 11.467, 5.4801, 0.81905], (t.size, 1)) * (1 + 0.1 * np.sin(t))[:, None]
    outputs = [
        figures.plot_error_norm(t, {"manual": err, "tuned": 0.8 * err}, tmp_path / "err.png", dpi=40),
        figures.plot_position_tracking(t, pos, ref, tmp_path / "track.png", dpi=40),
        figures.plot_path_3d(pos, ref, tmp_path / "path.png", dpi=40),
        figures.plot_gains(t, gains, None, tmp_path / "gains.png", dpi=40),
    ]
    for out in outputs:
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["err.png", "gains.png", "path.png", "track.png"]
    with pytest.raises(ValueError, match="names"):
        figures.plot_gains(t, gains, ["a", "b"], tmp_path / "bad.png")
    with pytest.raises(ValueError, match="extension"):
        figures.plot_error_norm(t, {"m": err}, tmp_path / "noext")
