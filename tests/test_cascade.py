"""The deployable controller (quadgen/data/controllers/cascade.toml): integral action with anti-windup,
the braking limit of a position step, and the motor lag, flown in quadgen's simulator.

The paper's controller is the same law with k_I = 0 and no braking limit; its figures are the
reproduction's (test_paper_manual_rmse_is_unchanged below) and must not move."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadgen.analysis.linearize import CHANNELS, linearize
from quadgen.analysis.margins import loop_margins, loop_transfer
from quadgen.analysis.motor_lag import max_motor_tau
from quadgen.analysis.trim import trim_point
from quadgen.model import build, layout
from quadgen.model.params import CONTROLLERS, DEPLOYED, ParamsError, controller_file, load_controller, load_params
from quadgen.sim.conditions.plant_params import plant_from_dict
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.engine.flight import mismatch_backend
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.reference.step_study import SquareSteps, tilt_deg
from quadgen.sim.reference.trajectories import CsvTrajectory
from quadgen.sim.scoring.metrics import FlightMetrics

I_X, I_Z = layout.CTRL_STATE.index("i_x"), layout.CTRL_STATE.index("i_z")


@pytest.fixture(scope="module")
def cascade():
    return load_controller("cascade")


def _hover(duration_s: float = 25.0, alt_m: float = 2.0) -> CsvTrajectory:
    """Take-off ramp to alt_m, then hover at the origin."""
    t = np.arange(0.0, duration_s + 0.001, 0.01)
    z = -alt_m * np.clip(t / 5.0, 0.0, 1.0)
    return CsvTrajectory(t, np.column_stack([np.zeros_like(t), np.zeros_like(t), z, np.zeros_like(t)]), "hover")


def _fly(params, scenario, trajectory, plant=None):
    pl = plant_from_dict(plant, params) if plant else None
    if pl is not None:
        scenario = pl.scenario(scenario)
    backend = mismatch_backend(load_backend("c", params), pl)
    log = fly(make_flight(params, scenario, trajectory, 1, backend), [0], gains=params.gains.to_vector())
    return log.t, log.x[:, 0], log.ref[:, 0]


def _lagged(tau: float):
    return dataclasses.replace(get_scenario("nominal"), name=f"lag{tau}", motor_tau_s=tau)


def test_paper_controller_has_no_integral_action():
    p = load_params()
    assert p.gains.kI_z == 0.0 and p.gains.kI_xy == 0.0
    assert p.controller.brake_acc_xy_mps2 >= 1000.0


def test_integrators_hold_without_integral_gain_and_move_with_it(cascade):
    """k_I = 0: the integrators pass through unchanged (the paper's law exactly); k_I > 0: a velocity
    error below its setpoint (vehicle sinking, NED v_z > 0) moves i_z negative (more thrust)."""
    model = build(cascade)
    x = np.zeros(12)
    x[2], x[5] = -2.0, 0.5                     # 2 m up, sinking at 0.5 m/s
    ref = layout.full_reference([0.0, 0.0, -2.0, 0.0])
    ctrl = np.zeros(layout.N_CTRL)
    ctrl[I_Z] = 0.25
    paper = load_params().gains.to_vector()
    nxt, _, _ = model["controller_step"](ctrl, x, ref, paper)
    assert float(nxt[I_Z]) == 0.25
    nxt, _, _ = model["controller_step"](ctrl, x, ref, cascade.gains.to_vector())
    assert float(nxt[I_Z]) < 0.25


def test_integral_action_removes_the_hover_error_of_a_heavier_vehicle(cascade):
    """Mass +30 % (the controller told the nominal mass): with integral action the altitude error is
    gone after the take-off; the same gains without it keep the proportional loops' steady error."""
    traj = SquareSteps(hold_s=4.0).trajectory()
    heavy = {"vehicle": {"m": 1.3 * cascade.vehicle.m}}
    no_int = dataclasses.replace(cascade, gains=dataclasses.replace(cascade.gains, kI_z=0.0, kI_xy=0.0))
    t, x, r = _fly(cascade, get_scenario("nominal"), traj, heavy)
    _, x0, r0 = _fly(no_int, get_scenario("nominal"), traj, heavy)
    late = t > t[-1] - 2.0                     # the last corner, held 2 s and more
    err = np.abs(x[late, 2] - r[late, 2]).max()
    err0 = np.abs(x0[late, 2] - r0[late, 2]).mean()
    assert err < 0.01 and err0 > 0.2, (err, err0)


def test_integrator_opposes_a_constant_push(cascade):
    """A constant 1 N push north: without integral action the vehicle is pushed off its position;
    with it, it holds the position."""
    scen = dataclasses.replace(get_scenario("nominal"), external_force=True, external_force_ned=(1.0, 0.0, 0.0))
    no_int = dataclasses.replace(cascade, gains=dataclasses.replace(cascade.gains, kI_z=0.0, kI_xy=0.0))
    t, x, r = _fly(cascade, scen, _hover())
    _, x0, r0 = _fly(no_int, scen, _hover())
    late = t > t[-1] - 2.0
    # Pushed north without integral action (x > x_r); held with it.
    assert (x0[late, 0] - r0[late, 0]).mean() > 0.05
    assert np.abs(x[late, 0] - r[late, 0]).max() < 0.01


@pytest.mark.parametrize("tau", [0.005, 0.05, 0.08, 0.12])
def test_square_steps_arrive_fast_without_overshoot(cascade, tau):
    """The 6 m square with motor lag tau: every corner within 0.3 m in under 2.5 s and for good, the
    overshoot below 0.3 m, the tilt within its limit (45 deg) and a few degrees of transient."""
    square = SquareSteps(hold_s=6.0)
    t, x, r = _fly(cascade, _lagged(tau), square.trajectory())
    for k, step in enumerate(square.figures(t, x, r)):
        assert step["time_to_0p3m_s"] is not None and 0.5 < step["time_to_0p3m_s"] < 2.5, (tau, k, step)
        assert step["overshoot_m"] < 0.3, (tau, k, step)
    assert tilt_deg(x).max() < 50.0


def test_paper_gains_crawl_into_the_corner(cascade):
    """What the deployable controller fixes: the paper's gains take over 4 s to within 0.3 m."""
    square = SquareSteps(hold_s=6.0)
    t, x, r = _fly(load_params(), _lagged(0.05), square.trajectory())
    first = square.figures(t, x, r)[0]["time_to_0p3m_s"]
    assert first is not None and first > 4.0


def test_deployable_gains_keep_margins_with_the_motor_lag_they_were_designed_for(cascade):
    """The claim of cascade.toml: at hover every loop cut at the plant input keeps 6 dB / 45 degrees
    with 120 ms of motor lag, and the loop stays stable well beyond (the integrators held,
    docs/linear.md); the paper's gains lose their margins below 20 ms."""
    tp = trim_point("hover", cascade, cascade.gains.to_vector(), motor_tau_s=0.12)
    assert linearize(tp, cascade).spectral_radius < 1
    for ch in CHANNELS:
        m = loop_margins(loop_transfer(tp, cascade, ch), ch)
        assert m.phase_margin_deg >= 45 and min(m.upper_gain_margin_db, m.lower_gain_margin_db) >= 6, ch
    assert max_motor_tau("hover", cascade, None, "stability").tau_max_s > 0.3
    paper = load_params()
    assert max_motor_tau("hover", paper, None, "margins").tau_max_s < 0.02


def test_named_controllers():


    assert controller_file("paper") is None and load_controller("paper") == load_params()
    assert DEPLOYED in CONTROLLERS and controller_file(DEPLOYED).is_file()
    with pytest.raises(ParamsError, match="unknown controller 'pid'"):
        controller_file("pid")


def test_paper_manual_rmse_is_unchanged():
    """The reproduction: the paper's controller (table 4, no integral action, no braking limit) on
    the nominal task flies 12.765e-3 rad RMSE of ||e_eta||, the figure before the deployable law."""


    p = load_params()
    log = fly(make_flight(p, "nominal", "paper", 1, "c"), [0])
    # 0.012764901064510843 in the records made before the deployable law (bench/results/*.json)
    assert FlightMetrics.from_errors(log.agent_err[:, 0]).rmse == pytest.approx(0.012764901064510843, rel=1e-12)
