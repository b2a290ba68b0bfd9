"""Reference trajectories: the section-5 task (docs/spec.md section 4), the helix, CSV and Python functions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from quadgen.model.params import load_params
from quadgen.sim.reference.trajectories import (
    CallableTrajectory,
    CsvTrajectory,
    HelixParams,
    get_trajectory,
    helix_trajectory,
    trajectory_names,
)
from quadgen.sim.reference.trajectory_base import TrajectoryError

DT = 1e-4


@pytest.fixture(scope="module")
def paper():
    return get_trajectory("paper", load_params().trajectory)


def velocity(traj, t: float, side: int) -> np.ndarray:
    """One-sided finite-difference velocity (m/s) just after (side=+1) or before (-1) t."""
    a, b = (t, t + DT) if side > 0 else (t - DT, t)
    r = traj.reference(np.array([a, b]))
    return (r[1, :3] - r[0, :3]) / DT


def test_paper_shape_and_defaults(paper):
    p = load_params().trajectory
    assert paper.duration == pytest.approx(45.0)
    assert paper.corner_times == pytest.approx((12.5, 32.5))
    t, ref = paper.sample(0.05)
    assert t.size == 901 and ref.shape == (901, 4)
    assert np.all(ref[:, 3] == 0.0)                               # psi_r = 0
    np.testing.assert_allclose(ref[0], 0.0, atol=1e-12)            # on the ground at the origin
    np.testing.assert_allclose(ref[-1], 0.0, atol=1e-12)
    assert np.all(ref[:, 2] <= 0.0)                                # NED: never below the ground
    assert -ref[:, 2].max() == 0.0 and -ref[:, 2].min() == pytest.approx(p.altitude_m)
    # Straight-line ramps, linear in time.
    z = paper.reference(np.array([2.5, 5.0, 7.5, 37.5, 40.0]))[:, 2]
    np.testing.assert_allclose(z, -p.altitude_m * np.array([0.25, 0.5, 0.75, 0.75, 0.5]))
    # Held at the ends.
    np.testing.assert_allclose(paper.reference(np.array([-3.0, 60.0])), 0.0, atol=1e-12)


def test_paper_is_continuous(paper):
    t = np.arange(0.0, 45.0, 1e-3)
    ref = paper.reference(t)
    step = np.abs(np.diff(ref[:, :3], axis=0)).max()
    assert step <= paper.circle_speed * 1e-3 * 1.001


def test_paper_circle_entered_tangentially(paper):
    r_m, speed = paper.radius_m, 2 * math.pi * paper.radius_m / paper.circle_s
    assert paper.circle_speed == pytest.approx(speed)
    for corner in paper.corner_times:
        # Before 12.5 s and after 32.5 s: hover (zero velocity); on the circle: the full speed.
        v_in = velocity(paper, corner, -1 if corner == 12.5 else +1)
        v_circle = velocity(paper, corner, +1 if corner == 12.5 else -1)
        assert np.linalg.norm(v_in) < 1e-9
        assert np.linalg.norm(v_circle) == pytest.approx(speed, rel=1e-3)
    hover = paper.reference(np.array([12.5]))[0, :3]
    centre = np.array([0.0, r_m, hover[2]])
    v = velocity(paper, 12.5, +1)
    radius = hover - centre
    # The velocity leaving the hover point is perpendicular to the radius (tangential entry) and
    # horizontal; the hover point is on the circle.
    assert abs(v @ radius) / (np.linalg.norm(v) * np.linalg.norm(radius)) < 1e-3
    assert abs(v[2]) < 1e-9
    assert np.linalg.norm(radius) == pytest.approx(r_m)
    # Every point of the lap is on the circle, at the hover altitude, at constant speed.
    t = np.linspace(12.5, 32.5, 2001)
    ref = paper.reference(t)
    np.testing.assert_allclose(np.hypot(ref[:, 0] - centre[0], ref[:, 1] - centre[1]), r_m, rtol=1e-12)
    np.testing.assert_allclose(ref[:, 2], hover[2])
    speeds = np.linalg.norm(np.diff(ref[:, :3], axis=0), axis=1) / np.diff(t)
    np.testing.assert_allclose(speeds, speed, rtol=1e-4)
    # One full lap: back at the hover point at 32.5 s.
    np.testing.assert_allclose(ref[-1, :3], hover, atol=1e-12)


def test_paper_follows_params():
    from dataclasses import replace

    p = replace(load_params().trajectory, radius_m=1.5, altitude_m=3.0, hover1_s=5.0)
    traj = get_trajectory("paper", p)
    assert traj.duration == pytest.approx(47.5)
    assert traj.corner_times == pytest.approx((15.0, 35.0))
    ref = traj.reference(np.array([15.0 + 10.0]))    # half a lap: opposite the hover point
    np.testing.assert_allclose(ref[0, :3], [0.0, 3.0, -3.0], atol=1e-12)


def test_helix():
    traj = get_trajectory("helix")
    hp = HelixParams()
    assert traj.duration == pytest.approx(hp.duration_s) == pytest.approx(60.0)
    t, ref = traj.sample(0.05)
    np.testing.assert_allclose(ref[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(ref[-1], 0.0, atol=1e-12)
    start, end = traj.corner_times
    r = traj.reference(np.array([start, 0.5 * (start + end), end]))
    np.testing.assert_allclose(-r[:, 2], [1.0, 2.0, 3.0])               # climbs 1 m -> 3 m
    np.testing.assert_allclose(r[:, :2], 0.0, atol=1e-12)              # whole turns: back above the origin
    inside = (t > start) & (t < end)
    assert np.all(np.diff(-ref[inside, 2]) > 0)
    custom = helix_trajectory(HelixParams(radius_m=1.0, turns=1.0))
    assert np.max(custom.reference(np.linspace(0, 60, 601))[:, 1]) == pytest.approx(2.0, rel=1e-3)


def test_unknown_name_lists_valid_names():
    assert set(trajectory_names()) == {"paper", "helix", "circle", "circle_heading", "figure8", "figure8_heading",
                                       "waypoints"}
    with pytest.raises(TrajectoryError, match="helix, paper"):
        get_trajectory("spiral")


# ---------------------------------------------------------------------------------------- CSV


def write(tmp_path: Path, text: str, name: str = "traj.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_csv_interpolates_and_holds(tmp_path):
    path = write(tmp_path, "yaw, T ,x,y,z\n0,0,0,0,0\n0.5,1,1,0,-1\n0.5,3,1,2,-1\n")
    traj = get_trajectory(str(path))
    assert isinstance(traj, CsvTrajectory)
    assert traj.duration == 3.0
    ref = traj.reference(np.array([-1.0, 0.5, 2.0, 3.0, 10.0]))
    np.testing.assert_allclose(ref, [
        [0, 0, 0, 0], [0.5, 0, -0.5, 0.25], [1, 1, -1, 0.5], [1, 2, -1, 0.5], [1, 2, -1, 0.5],
    ])


def test_csv_yaw_is_unwrapped(tmp_path):
    path = write(tmp_path, "t,x,y,z,yaw\n0,0,0,0,3.0\n1,0,0,0,-3.0\n")
    yaw = CsvTrajectory.from_file(path).reference(np.array([0.5]))[0, 3]
    assert yaw == pytest.approx(math.pi)          # the short way round, not through 0


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        ("t,x,y,z,yaw\n0,0,0,0,0\n1,0,abc,0,0\n", 3, "column 'y': 'abc' is not a number"),
        ("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,0,0\n2,nan,0,0,0\n", 4, "column 'x': 'nan' is not finite"),
        ("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,inf,0\n", 3, "column 'z': 'inf' is not finite"),
        ("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,0,0\n1,0,0,0,0\n", 4, "not after the previous time"),
        ("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,0,0\n1.5,0,0,0,0\n", 4, "strictly increasing"),
        ("t,x,y,yaw\n0,0,0,0\n1,0,0,0\n", 1, "missing required column.*'z'"),
        ("t,x,y,z,yaw,vx\n0,0,0,0,0,0\n1,0,0,0,0,0\n", 1, "unknown column.*'vx'"),
        ("t,x,y,z,yaw,x\n0,0,0,0,0,0\n", 1, "appears twice"),
        ("t,x,y,z,yaw\n0,0,0,0,0\n", 2, "at least 2 data rows"),
        ("t,x,y,z,yaw\n", 1, "at least 2 data rows"),
        ("t,x,y,z,yaw\n0.5,0,0,0,0\n1,0,0,0,0\n", 2, "first time must be 0"),
        ("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,0\n", 3, "expected 5 values, got 4"),
        ("0,0,0,0,0\n1,0,0,0,0\n", 1, "header row .* is required"),
        ("", 1, "empty file"),
        ("# a comment\nt,x,y,z,yaw\n0,0,0,0,0\n\n1,0,0,0,x\n", 5, "not a number"),
    ],
)
def test_csv_errors_name_the_line(tmp_path, text, line, match):
    path = write(tmp_path, text)
    with pytest.raises(TrajectoryError, match=match) as info:
        CsvTrajectory.from_file(path)
    assert info.value.line == line
    assert f"{path}:{line}:" in str(info.value)


def test_csv_missing_file(tmp_path):
    with pytest.raises(TrajectoryError, match="file not found"):
        CsvTrajectory.from_file(tmp_path / "nope.csv")


# ----------------------------------------------------------------------------------- callable


def test_callable_vectorised_scalar_and_rows():
    vec = CallableTrajectory(lambda t: (np.cos(t), np.sin(t), -1.0, 0.0), 10.0)
    sca = CallableTrajectory(lambda t: (math.cos(t), math.sin(t), -1.0, 0.0), 10.0)
    rows = CallableTrajectory(lambda t: np.stack([np.cos(t), np.sin(t), -np.ones_like(t), 0 * t], 1), 10.0)
    t = np.linspace(-1.0, 11.0, 4)                     # four samples: (4, 4) must not be ambiguous
    expected = np.stack([np.cos(np.clip(t, 0, 10)), np.sin(np.clip(t, 0, 10)), -np.ones(4), np.zeros(4)], 1)
    for traj in (vec, sca, rows):
        np.testing.assert_allclose(traj.reference(t), expected, atol=1e-15)
    assert "scalar" in repr(sca) and "rows" in repr(rows)


def test_callable_validation():
    with pytest.raises(TrajectoryError, match="non-finite value at t = 5.0"):
        CallableTrajectory(lambda t: (1.0 / (t - 5.0) if t != 5.0 else math.nan, 0.0, 0.0, 0.0), 10.0)
    with pytest.raises(TrajectoryError, match="4 numbers"):
        CallableTrajectory(lambda t: (0.0, 0.0, 0.0), 10.0)
    with pytest.raises(TrajectoryError, match="duration"):
        CallableTrajectory(lambda t: (0.0, 0.0, 0.0, 0.0), 0.0)
    with pytest.raises(TrajectoryError, match="callable"):
        CallableTrajectory(3.0, 1.0)  # type: ignore[arg-type]
    # Probed at 0, 5 and 10 s on construction; a bad value elsewhere is caught when sampled.
    late = CallableTrajectory(lambda t: (np.where(np.asarray(t) == 8.0, np.inf, 0.0), 0.0, 0.0, 0.0), 10.0)
    with pytest.raises(TrajectoryError, match="non-finite value at t = 8.0"):
        late.reference(np.array([1.0, 8.0]))
