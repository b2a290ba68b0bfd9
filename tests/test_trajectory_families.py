"""The smooth trajectory families: C2 references (bounded jerk, continuous velocity and acceleration
at every phase boundary), the paper's phases, speed and size as asked, yaw along the path."""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.sim.reference.trajectories import get_trajectory
from quadgen.sim.reference.trajectory_base import TrajectoryError
from quadgen.sim.reference.trajectory_families import (
    FAMILIES,
    SmoothPathTrajectory,
    circle_trajectory,
    figure8_trajectory,
    progress,
    random_waypoint_trajectory,
    smoothstep5,
)

DT = 0.0025


def _table(traj):
    t = np.arange(int(round(traj.duration / DT)) + 1) * DT
    return t, traj.reference_table(t, feedforward=True)


def test_progress_and_smoothstep_are_c2():
    s = np.linspace(0.0, 1.0, 20001)
    for f in (smoothstep5(s), progress(s, 0.125)):
        d1, d2 = np.gradient(f, s), np.gradient(np.gradient(f, s), s)
        assert f[0] == 0.0 and f[-1] == pytest.approx(1.0, abs=1e-12)
        assert abs(d1[0]) < 1e-3 and abs(d1[-1]) < 1e-3 and abs(d2[1]) < 0.05 and abs(d2[-2]) < 0.05
        assert np.all(np.diff(f) >= 0)
        assert np.max(np.abs(np.diff(d2))) < 0.1      # no jump of the second derivative (it reaches 14)
    cruise = np.gradient(progress(s, 0.125), s)[(s > 0.2) & (s < 0.8)]
    np.testing.assert_allclose(cruise, 1 / 0.875, rtol=1e-9)


@pytest.mark.parametrize("name", list(FAMILIES))
def test_named_families_are_smooth_and_fly_the_papers_phases(name):
    traj = get_trajectory(name)
    assert isinstance(traj, SmoothPathTrajectory) and traj.duration == 45.0
    t, tab = _table(traj)
    np.testing.assert_allclose(tab[0, 0:3], 0.0, atol=1e-12)             # on the ground at the origin
    assert tab[-1, 2] == pytest.approx(0.0, abs=1e-12)                    # and back on the ground
    hover = (t > 12.0) & (t < 12.5)
    np.testing.assert_allclose(tab[hover, 2], -2.0, atol=1e-12)           # the paper's altitude
    vel, acc = tab[:, 4:7], tab[:, 7:10]
    jerk = np.max(np.abs(np.diff(acc, axis=0))) / DT
    assert np.all(np.isfinite(tab)) and jerk < 20.0                      # C2: the acceleration has no step
    for boundary in (10.0, 12.5, 32.5, 35.0):                             # velocity and acceleration ~0 there
        k = int(round(boundary / DT))
        assert np.max(np.abs(vel[k - 1:k + 2])) < 1e-3 and np.max(np.abs(acc[k - 1:k + 2])) < 0.05, (name, boundary)
    yaw_rate = np.gradient(tab[:, 3], t)
    assert np.max(np.abs(np.diff(yaw_rate))) < 0.05                       # yaw smooth too (no wrap jumps)


@pytest.mark.parametrize("make", [lambda: circle_trajectory(radius_m=3.0, speed_mps=1.5, yaw="path"),
                                  lambda: figure8_trajectory(length_m=5.0, speed_mps=1.5, yaw="path"),
                                  lambda: random_waypoint_trajectory(seed=7, legs=4, speed_mps=1.5, yaw="path")])
def test_speed_and_heading(make):
    traj = make()
    t, tab = _table(traj)
    cruise = (t > 15.5) & (t < 29.5)
    speed = np.hypot(tab[cruise, 4], tab[cruise, 5])
    length = np.sum(np.hypot(*np.diff(tab[(t >= 12.5) & (t <= 32.5), 0:2], axis=0).T))
    assert length == pytest.approx(traj.length_m, rel=0.05 if "waypoints" in traj.name else 1e-3)
    if "circle" in traj.name:
        np.testing.assert_allclose(speed, 1.5, rtol=1e-3)
    else:
        assert np.mean(speed) == pytest.approx(1.5, rel=0.15)
    heading = np.arctan2(tab[cruise, 5], tab[cruise, 4])
    diff = np.pi - np.mod(np.pi - (tab[cruise, 3] - heading), 2 * np.pi)
    assert np.max(np.abs(diff)) < 1e-3                                    # yaw = direction of flight


def test_circle_geometry_and_fixed_yaw():
    traj = circle_trajectory(radius_m=4.0, turns=1.5, yaw="fixed", yaw_rad=0.3)
    _, tab = _table(traj)
    path = tab[(tab[:, 2] == -2.0)]
    np.testing.assert_allclose(np.hypot(path[:, 0], path[:, 1] - 4.0), 4.0, atol=1e-9)
    np.testing.assert_allclose(tab[:, 3], 0.3)
    np.testing.assert_allclose(tab[-1, 0:2], [0.0, 8.0], atol=1e-9)       # half a turn past the start


def test_waypoints_reproducible_by_seed():
    a, b, c = (random_waypoint_trajectory(seed=s) for s in (3, 3, 4))
    t = np.linspace(0, 45, 901)
    assert np.array_equal(a.reference(t), b.reference(t)) and not np.allclose(a.reference(t), c.reference(t))


@pytest.mark.parametrize(("make", "match"), [
    (lambda: circle_trajectory(radius_m=0.0), "'radius_m' must be a positive number"),
    (lambda: circle_trajectory(speed_mps=1.0, turns=1.0), "not both"),
    (lambda: figure8_trajectory(length_m=-1.0), "'length_m'"),
    (lambda: random_waypoint_trajectory(legs=0), "'legs'"),
    (lambda: circle_trajectory(yaw="north"), "yaw must be one of fixed, path"),
    (lambda: circle_trajectory(ramp_s=15.0), "more than half the path"),
    (lambda: circle_trajectory(takeoff_s=0.0), "'takeoff_s' must be positive"),
])
def test_bad_parameters(make, match):
    with pytest.raises(TrajectoryError, match=match):
        make()


def test_feedforward_is_meaningful_on_a_smooth_family(params):
    """The paper's controller has no feed-forward and lags kP1_xy = 0.6 1/s behind a moving reference
    (metres); with the smooth family's velocity and acceleration fed forward it follows within decimetres."""
    from quadgen.sim.engine.runner import fly
    from quadgen.sim.learning.env import make_flight

    lag = {}
    for ff in (False, True):
        log = fly(make_flight(params, "nominal", "figure8", 1, "c", feedforward=ff), [0])
        lag[ff] = float(np.max(np.linalg.norm(log.x[:, 0, 0:3] - log.ref[:, 0, 0:3], axis=1)))
        assert np.all(np.isfinite(log.err_norm)) and float(np.max(log.err_norm)) < 0.5
    assert lag[False] > 2.0 and lag[True] < 0.4
