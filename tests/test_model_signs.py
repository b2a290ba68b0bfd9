"""docs/spec.md section 1 sign tests: hover equilibrium, climb direction, mixer torque signs."""

from __future__ import annotations

import numpy as np

from quadgen.model import layout
from tests.helpers import fly_casadi


def _hover_thrust(params) -> float:
    return params.vehicle.m * params.vehicle.g / 4


def test_hover_is_an_equilibrium(model, params):
    x = np.zeros(12)
    x[2] = -2.0  # 2 m above the ground (NED)
    xdot = np.array(model["plant_rhs"](x, [_hover_thrust(params)] * 4, np.zeros(layout.N_DIST))).ravel()
    np.testing.assert_allclose(xdot, 0.0, atol=1e-12)
    # and the controller, at the hover reference, commands exactly the hover thrust
    ref = layout.full_reference([0, 0, -2, 0])
    _, thrusts, aux = model["controller_step"](np.zeros(layout.N_CTRL), x, ref, params.gains.to_vector())
    np.testing.assert_allclose(np.array(thrusts).ravel(), _hover_thrust(params), rtol=1e-12)
    assert float(aux[layout.AUX.index("saturated")]) == 0.0


def test_more_thrust_accelerates_up(model, params):
    x = np.zeros(12)
    x[2] = -2.0
    xdot = np.array(model["plant_rhs"](x, [_hover_thrust(params) * 1.1] * 4, np.zeros(layout.N_DIST))).ravel()
    assert xdot[5] < 0  # NED: up is -z


def _angular_acc(model, params, boost):
    t = np.full(4, _hover_thrust(params))
    t[list(boost)] += 0.1
    x = np.zeros(12)
    x[2] = -2
    return np.array(model["plant_rhs"](x, t, np.zeros(layout.N_DIST))).ravel()[9:12]


def test_mixer_signs(model, params):
    # PX4 Quad-X: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW (0-based below)
    pdot, qdot, rdot = _angular_acc(model, params, (1, 2))  # motors 2 + 3: left side
    assert pdot > 0 and abs(qdot) < 1e-12 and abs(rdot) < 1e-12  # roll right
    pdot, qdot, rdot = _angular_acc(model, params, (0, 2))  # motors 1 + 3: front
    assert qdot > 0 and abs(pdot) < 1e-12 and abs(rdot) < 1e-12  # pitch nose up
    pdot, qdot, rdot = _angular_acc(model, params, (0, 1))  # motors 1 + 2: CCW rotors
    assert rdot > 0 and abs(pdot) < 1e-12 and abs(qdot) < 1e-12  # yaw right


def test_positive_pitch_accelerates_backwards_and_roll_right_goes_east(model, params):
    t = [_hover_thrust(params)] * 4
    x = np.zeros(12)
    x[2] = -2
    x[7] = 0.1  # nose up
    assert float(model["plant_rhs"](x, t, np.zeros(layout.N_DIST))[3]) < 0  # towards -x (south)
    x[7], x[6] = 0.0, 0.1  # roll right
    assert float(model["plant_rhs"](x, t, np.zeros(layout.N_DIST))[4]) > 0  # towards +y (east)


def test_climb_reference_climbs(model, params):
    x0 = np.zeros(12)
    x0[2] = -1.0
    traj = fly_casadi(model, params, x0, [0, 0, -2.0, 0], 3.0)
    assert traj[2, -1] < -1.9  # climbed to about 2 m
    assert np.all(np.diff(traj[2, :200]) <= 1e-12)  # z decreases from the start: it climbs
