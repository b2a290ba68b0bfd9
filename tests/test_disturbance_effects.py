"""Each disturbance of docs/spec.md section 7 has the right sign and size in the closed loop or the plant."""

from __future__ import annotations

import numpy as np

from quadgen.model import layout
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.reference.trajectories import CallableTrajectory

D = {name: i for i, name in enumerate(layout.DIST)}


def _hover(seconds=20.0, altitude=2.0):
    return CallableTrajectory(lambda t: (0.0 * t, 0.0 * t, -altitude + 0.0 * t, 0.0 * t), seconds)


def test_drag_decelerates(model, params):
    x = np.zeros(12)
    x[2], x[3], x[4] = -2.0, 2.0, -1.0  # flying north-west at hover attitude
    d = np.zeros(layout.N_DIST)
    d[D["drag_xy"]] = 0.15
    hover = params.vehicle.m * params.vehicle.g / 4
    acc = np.array(model["plant_rhs"](x, [hover] * 4, d)).ravel()[3:6]
    np.testing.assert_allclose(acc, [-0.3, 0.15, 0.0], atol=1e-12)  # a = -drag * v, opposing the motion


def test_gyroscopic_torque_couples_roll_and_pitch(model, params):
    x = np.zeros(12)
    x[2], x[9] = -2.0, 1.0  # rolling at 1 rad/s
    d = np.zeros(layout.N_DIST)
    d[D["rotor_inertia"]] = 3e-5
    thrusts = np.array([3.2, 3.2, 2.7, 2.7])  # CCW rotors faster: net rotor momentum along +z (down)
    base = np.array(model["plant_rhs"](x, thrusts, np.zeros(layout.N_DIST))).ravel()
    with_gyro = np.array(model["plant_rhs"](x, thrusts, d)).ravel()
    omega = np.sqrt(thrusts / params.vehicle.b)
    h = 3e-5 * (-omega[0] - omega[1] + omega[2] + omega[3])
    # M_gyro = -omega x (h e3) = -(p e1) x (h e3) = p h e2
    assert abs((with_gyro[10] - base[10]) * params.vehicle.Iyy - 1.0 * h) < 1e-6 * abs(h)


def test_steady_wind_leans_into_it_and_drifts_downwind_uncorrected(params):
    scen = get_scenario("wind").replace(turbulence=False, gust=False)
    wind = np.array(scen.mean_wind_ned)
    assert np.linalg.norm(wind[:2]) > 1.0
    flight = make_flight(params, scen, _hover(20.0), 1, "c")
    log = fly(flight, [0])
    x_end = log.x[-1, 0]
    # holds position (integral-free PD: a small steady offset downwind is allowed)...
    assert np.linalg.norm(x_end[0:2]) < 0.5
    # ...by leaning into the wind: the thrust tilts against it, as much as drag needs
    tilt_dir = np.array([-np.sin(x_end[7]), np.sin(x_end[6])])  # horizontal thrust direction (small angles)
    assert tilt_dir @ wind[:2] < 0
    expected = np.arctan(scen.drag_xy * np.linalg.norm(wind[:2]) / params.vehicle.g)
    assert abs(np.hypot(x_end[6], x_end[7]) - expected) < 0.25 * expected
    # uncorrected (no position loop): the vehicle drifts downwind
    weak = params.gains.to_vector()
    weak[2] = weak[3] = weak[4] = 1e-9  # kP1_xy, kP2_xy, kD_xy ~ 0: attitude held level, no x-y correction
    flight = make_flight(params, scen, _hover(10.0), 1, "c")
    log = fly(flight, [0], gains=weak)
    drift = log.x[-1, 0, 0:2]
    assert drift @ wind[:2] / np.linalg.norm(wind[:2]) > 5.0  # metres downwind after 10 s


def test_gps_bias_with_a_true_origin_shifts_the_flown_path_by_the_bias(params):
    scen = get_scenario("gps_bias").replace(gps_walk=(0.0, 0.0, 0.0), gps_origin_at_arming=False)
    flight = make_flight(params, scen, _hover(20.0), 1, "c")
    log = fly(flight, [5])
    bias = flight.disturbance.gps_bias[0]
    assert np.linalg.norm(bias) > 0.1
    err = log.x[-1, 0, 0:3] - log.ref[-1, 0, 0:3]  # the controller steers the *measured* position to ref
    np.testing.assert_allclose(err, -bias, atol=0.03)
    # ... and on the ground at arming it already sees a position error of the size of the bias,
    # so it asks for a tilt that the vehicle, sitting level, cannot follow.
    assert log.err_norm[1, 0] > 0.1


def test_gps_origin_at_arming_cancels_the_constant_bias(params):
    """PX4 sets the local origin at the estimated position on arming: the same seed (same bias
    drawn) flies exactly as without GPS error once the walk is off."""
    scen = get_scenario("gps_bias").replace(gps_walk=(0.0, 0.0, 0.0))
    assert scen.gps_origin_at_arming
    flight = make_flight(params, scen, _hover(20.0), 1, "c")
    log = fly(flight, [5])
    assert np.linalg.norm(flight.disturbance.gps_bias[0]) > 0.1
    clean = fly(make_flight(params, "nominal", _hover(20.0), 1, "c"), [5])
    np.testing.assert_allclose(log.x, clean.x, atol=1e-12)
    # with the walk on, the error is the drift since arming: small at first, growing with time
    walk = fly(make_flight(params, "gps_bias", _hover(20.0), 1, "c"), [5])
    drift = np.linalg.norm(walk.x[:, 0, 0:3] - walk.ref[:, 0, 0:3], axis=1)
    assert drift[1] < 0.02 and drift[-1] > 0.05


def test_sensor_noise_raises_the_error_rmse(params):
    flight = make_flight(params, "nominal", "paper", 1, "c")
    nominal = fly(flight, [0]).agent_err[:, 0]
    flight = make_flight(params, "sensor_noise", "paper", 1, "c")
    noisy = fly(flight, [0]).agent_err[:, 0]
    rmse = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rmse(noisy) > 1.1 * rmse(nominal)
