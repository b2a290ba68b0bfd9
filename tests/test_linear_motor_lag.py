"""Motor lag in the linear analysis: the lagged closed loop against the simulator, the limit of a
vanishing lag, the largest tolerated motor time constant, and the measurement-noise gain."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from quadgen.analysis.linear_cli import linearize_main
from quadgen.analysis.linearize import linearize, modes
from quadgen.analysis.margins import loop_margins, loop_transfer
from quadgen.analysis.motor_lag import CHANNELS, max_motor_tau, search_tau
from quadgen.analysis.noise_gain import noise_gains, sensor_noise_std
from quadgen.analysis.trim import MOTOR_STATE, check_motor_tau, lag_factor, trim_point
from quadgen.model import layout
from quadgen.model.motor import motor_lag_factor


@pytest.fixture(scope="module")
def backend(params):
    from quadgen.sim.engine.backend import load_backend

    return load_backend("numpy", params)


def _sim_step(backend, s, r, gains, lag):
    """The simulator's closed_loop_step on s = (x, ctrl, motors), no noise, no disturbance."""
    n, nf = layout.N_STATE, len(layout.FILTER_STATE)
    ctrl = np.r_[s[n:n + nf], np.zeros(len(layout.INTEGRATOR_STATE))]  # the integrators held at 0
    out = backend.closed_loop_step(s[None, :n], s[None, n + nf:], ctrl[None],
                                   r[None], gains[None], np.zeros((1, layout.N_DIST)), np.zeros((1, n)),
                                   np.full((1, 1), lag))
    x_next, m_next, c_next = (np.asarray(v)[0] for v in out[:3])
    return np.concatenate([x_next, c_next[:nf], m_next])


def test_lag_factor_is_the_simulators(params):
    dt = params.controller.dt
    assert lag_factor(params, 0.05) == pytest.approx(1 - math.exp(-dt / 0.05), rel=1e-15)
    assert lag_factor(params, 0.05) == float(motor_lag_factor(dt, 0.05))
    assert lag_factor(params, 0.0) == 1.0
    for bad in (-0.01, math.nan, math.inf, 11.0, "0.05", True):
        with pytest.raises(ValueError, match="motor time constant"):
            check_motor_tau(bad)


@pytest.mark.parametrize("name", ["hover", "banked"])
def test_lagged_linearisation_matches_the_simulator(params, backend, name):
    """The 20-state A of the lagged loop equals central differences of the generated simulator's own
    closed_loop_step (its motor lag included) at the trim, and the trim is its fixed point."""
    tp = trim_point(name, params, motor_tau_s=0.05)
    assert tp.states[-4:] == MOTOR_STATE and np.allclose(tp.motors, tp.thrusts, atol=1e-12)
    lin = linearize(tp, params)
    assert lin.A.shape == (20, 20) and lin.sys.dt == params.controller.dt
    if name == "hover":
        np.testing.assert_allclose(_sim_step(backend, tp.s, tp.ref, tp.gains, tp.lag), tp.s, atol=1e-10)
        eps = 1e-6
        num = np.zeros((20, 20))
        for j in range(20):
            e = np.zeros(20)
            e[j] = eps
            num[:, j] = (_sim_step(backend, tp.s + e, tp.ref, tp.gains, tp.lag)
                         - _sim_step(backend, tp.s - e, tp.ref, tp.gains, tp.lag)) / (2 * eps)
        np.testing.assert_allclose(lin.A, num, atol=2e-6, rtol=0)
    assert lin.spectral_radius < 1.0


def test_a_vanishing_lag_leaves_the_unlagged_poles(params):
    """tau -> 0: the 20 poles are the 16 without lag plus four at exp(-dt/tau) (about 0 here)."""
    z0 = np.linalg.eigvals(linearize(trim_point("hover", params), params).A)
    z = np.linalg.eigvals(linearize(trim_point("hover", params, motor_tau_s=1e-4), params).A)
    small = np.abs(z) < 1e-3
    assert int(np.sum(small)) == 4
    big = z[~small]
    for p in z0:
        assert np.min(np.abs(big - p)) < 1e-3


def test_manual_gains_motor_lag_limits(params):
    """Manual gains at hover: the altitude loop (k_P1,z k_P2,z = 176 s^-2, untuned) is the first to go,
    at about 112 ms for stability and at about 19 ms for a 45 degree phase margin."""
    stab = max_motor_tau("hover", params, criterion="stability")
    assert 0.10 < stab.tau_max_s < 0.12 and not stab.capped
    assert stab.limited_by.startswith("unstable mode (") and stab.limited_by.split("(")[1].split(",")[0] in ("z", "vz")
    assert linearize(trim_point("hover", params, motor_tau_s=stab.tau_max_s), params).spectral_radius < 1
    over = linearize(trim_point("hover", params, motor_tau_s=stab.tau_fail_s), params)
    assert over.spectral_radius >= 1 and modes(over.A, over.dt)[0].state in ("z", "vz")
    mar = max_motor_tau("hover", params, criterion="margins", min_gm_db=6.0, min_pm_deg=45.0)
    assert 0.015 < mar.tau_max_s < 0.025 and mar.limited_by.startswith("thrust loop: PM")
    at_max = trim_point("hover", params, motor_tau_s=mar.tau_max_s)
    assert loop_margins(loop_transfer(at_max, params, "thrust"), "thrust").phase_margin_deg >= 45.0 - 0.05
    # the attitude loops keep their margins at SIH's 50 ms: the inner loop is not what limits
    tp = trim_point("hover", params, motor_tau_s=0.05)
    for ch in ("roll", "pitch"):
        m = loop_margins(loop_transfer(tp, params, ch), ch)
        assert m.phase_margin_deg > 60 and m.lower_gain_margin_db > 6
    thrust = loop_margins(loop_transfer(tp, params, "thrust"), "thrust")
    assert thrust.phase_margin_deg < 30
    assert set(CHANNELS) == {"roll", "pitch", "yaw", "thrust"}


def test_softer_altitude_gains_tolerate_more_lag(params):
    """A gain set with a softer altitude loop (k_P1,z = 2, k_P2,z = 8) keeps 45 degrees up to more
    than 50 ms: what the search reports moves with the gains (no fixed answer)."""
    k = params.gains.to_vector()
    k[layout.GAINS.index("kP1_z")], k[layout.GAINS.index("kP2_z")] = 2.0, 8.0
    soft = max_motor_tau("hover", params, k, criterion="margins")
    manual = max_motor_tau("hover", params, criterion="margins")
    assert soft.tau_max_s > 0.05 > manual.tau_max_s


def test_search_tau_brackets_a_known_threshold():
    def check(tau):
        return tau < 0.0373, None if tau < 0.0373 else "too slow"

    r = search_tau(check, "synthetic", tol=1e-5)
    assert r.tau_max_s < 0.0373 <= r.tau_fail_s and r.tau_fail_s - r.tau_max_s <= 1e-5
    assert r.limited_by == "too slow" and not r.capped
    assert search_tau(lambda tau: (True, None), "always").capped
    never = search_tau(lambda tau: (False, "never"), "never")
    assert never.tau_max_s == 0.0 and never.evaluations == 1


# --------------------------------------------------------------------------------------------------
# Noise gain


def test_noise_gain_of_the_derivative_is_its_first_sample(params):
    """The immediate (feedthrough) response of the motor commands to roll-rate noise is the inner
    loop's high-frequency gain k_P2 + k_D N / (1 + N dt) of eq (13), times Ixx, through the mixer."""
    from quadgen.analysis.linearize import trim_jacobians
    from quadgen.model.functions import build

    tp = trim_point("hover", params)
    fns = trim_jacobians(tp, params)
    _, _, d_t = (np.asarray(v) for v in fns.noise(tp.s, tp.ref, tp.gains, 0.0, 1.0))
    g, c = params.gains, params.controller
    hf = g.kP2_att + g.kD_att * c.derivative_filter_N / (1 + c.derivative_filter_N * c.dt)
    mix = build(params)["motor_thrusts"]
    want = (np.asarray(mix(0.0, [-params.vehicle.Ixx * hf, 0.0, 0.0])).ravel()
            - np.asarray(mix(0.0, [0.0, 0.0, 0.0])).ravel())
    np.testing.assert_allclose(d_t[:, layout.STATE.index("p")], want, rtol=1e-9)


def test_noise_gain_matches_a_noisy_flight(params, backend):
    """RMS motor-command deviation of the simulator hovering with white roll-rate noise (64 vehicles,
    2000 steps each) against the linear prediction."""
    tp = trim_point("hover", params)
    ng = noise_gains(tp, params)
    sigma = 0.01
    ip = layout.STATE.index("p")
    n, steps = 64, 2000
    rng = np.random.default_rng(7)
    x = np.tile(tp.x, (n, 1))
    ctrl = np.tile(np.r_[tp.ctrl, np.zeros(len(layout.INTEGRATOR_STATE))], (n, 1))
    motors = np.tile(tp.thrusts, (n, 1))
    ref = np.tile(tp.ref, (n, 1))
    gains = np.tile(tp.gains, (n, 1))
    d, lag = np.zeros((n, layout.N_DIST)), np.ones((n, 1))
    dev = []
    for k in range(steps):
        noise = np.zeros((n, layout.N_STATE))
        noise[:, ip] = sigma * rng.standard_normal(n)
        x, motors, ctrl, t_cmd, _ = (np.asarray(v) for v in backend.closed_loop_step(
            x, motors, ctrl, ref, gains, d, noise, lag))
        if k >= 200:
            dev.append(t_cmd - tp.thrusts)
    rms = np.sqrt(np.mean(np.concatenate(dev) ** 2, axis=0))
    np.testing.assert_allclose(rms, ng.gain[:, ip] * sigma, rtol=0.05)
    std = np.zeros(layout.N_STATE)
    std[ip] = sigma
    np.testing.assert_allclose(ng.rms(std), ng.gain[:, ip] * sigma)
    assert np.all(ng.rms(sensor_noise_std("sih_gyro")) > ng.rms(sensor_noise_std("sensor_noise") * (
        np.arange(layout.N_STATE) >= layout.STATE.index("p"))))
    with pytest.raises(ValueError, match="unknown noise level"):
        sensor_noise_std("loud")


def test_unstable_loop_has_no_noise_gain(params):
    tp = trim_point("hover", params, motor_tau_s=0.2)
    with pytest.raises(ValueError, match="not stable"):
        noise_gains(tp, params)


# --------------------------------------------------------------------------------------------------
# CLI


def test_linearize_cli_with_motor_lag(capsys):
    assert linearize_main(["--motor-tau", "0.05", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["motor_tau_s"] == 0.05 and rep["trim"]["motor_tau_s"] == 0.05
    assert len(rep["modes"]) == 20 and rep["state_space"]["states"][-4:] == list(MOTOR_STATE)
    tol = rep["motor_lag_tolerance"]
    assert 0.10 < tol["stability"]["tau_max_s"] < 0.12
    assert tol["margins"]["tau_max_s"] < 0.05 and tol["min_pm_deg"] == 45.0
    assert rep["margins"]["thrust"]["phase_margin_deg"] < 30
    assert rep["noise_gain"]["motor_rms_N"]["sih_gyro"] > 0


def test_linearize_cli_motor_lag_text_and_margin_flags(capsys):
    assert linearize_main(["--motor-tau", "0.02", "--min-pm", "30", "--min-gm", "3"]) == 0
    out = capsys.readouterr().out
    assert "20 states, motor lag tau = 20 ms" in out
    assert "GM >= 3 dB and PM >= 30 deg" in out and "largest motor time constant" in out
    assert "noise gain" in out


@pytest.mark.parametrize("argv, msg", [
    (["--motor-tau", "-0.05"], "motor time constant"),
    (["--motor-tau", "x"], "motor time constant"),
    (["--motor-tau", "inf"], "motor time constant"),
    (["--min-pm", "-3"], ">= 0"),
])
def test_linearize_cli_bad_motor_lag_input(argv, msg, capsys):
    assert linearize_main(argv) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err


# --------------------------------------------------------------------------------------------------
# The shipped PX4 gain set and the position-step trajectory


def test_px4_gain_set_is_robust_to_sih_motor_lag(params):
    """quadgen/data/gains_px4.toml: the manual attitude gains (the agent's box unchanged) with a softer
    altitude loop that keeps 6 dB / 45 degrees on every loop at SIH's 50 ms at every trim point."""
    from importlib import resources

    from quadgen.sim.conditions.gains_file import load_gains

    path = resources.files("quadgen") / "data" / "gains_px4.toml"
    k = load_gains(str(path), params)
    manual = params.gains.to_vector()
    np.testing.assert_array_equal(k[list(layout.TUNED_INDEX)], manual[list(layout.TUNED_INDEX)])
    for at in ("hover", "forward", "banked"):
        tp = trim_point(at, params, k, motor_tau_s=0.05)
        assert linearize(tp, params).spectral_radius < 1
        for ch in CHANNELS:
            m = loop_margins(loop_transfer(tp, params, ch), ch)
            assert m.phase_margin_deg >= 45 and min(m.upper_gain_margin_db, m.lower_gain_margin_db) >= 6, (at, ch)
    assert max_motor_tau("hover", params, k, "margins").tau_max_s > 0.05


def test_position_step_trajectory(params):
    """bench/trajectories/position_steps.csv: steps of 1 and 2 m (one controller period long) in x, y
    and z, 5 s apart, after a take-off ramp; it loads as a quadgen trajectory."""
    from pathlib import Path

    from quadgen.sim.reference.trajectories import CsvTrajectory

    csv = Path(__file__).resolve().parents[1] / "bench" / "trajectories" / "position_steps.csv"
    traj = CsvTrajectory.from_file(csv)
    t = traj.times
    ref = traj.reference(t)
    jumps = np.nonzero(np.diff(t) <= params.controller.dt + 1e-12)[0]
    sizes = np.abs(ref[jumps + 1, 0:3] - ref[jumps, 0:3])
    assert len(jumps) >= 8 and set(np.unique(sizes[sizes > 0])) == {1.0, 2.0}
    assert {int(i) for i in np.nonzero(sizes.max(axis=0) == 2.0)[0]} == {0, 1, 2}     # 2 m in x, y and z
    assert np.all(np.diff(t[jumps]) >= 5.0 - 1e-9) and np.all(ref[1:, 2] < 0)
