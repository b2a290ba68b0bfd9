"""Trim points, CasADi linearisation against python-control's own, inner-loop poles against the
analytic characteristic polynomials, loop margins, figures and the ``quadgen linearize`` CLI."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from quadgen.analysis.linear_cli import linearize_main
from quadgen.analysis.linear_inputs import load_gains_file, parse_action
from quadgen.analysis.linearize import (
    CHANNELS,
    continuous_attitude_loop,
    continuous_plant,
    discrete_to_continuous,
    gains_from_action,
    jacobian_functions,
    linearize,
    modes,
)
from quadgen.analysis.margins import (
    ClosedLoopModalLoops,
    StateSpaceLoops,
    all_loop_margins,
    batch_margins,
    loop_state_space,
    loop_transfer,
)
from quadgen.analysis.trim import (
    CL_STATE,
    FF_INDEX,
    POSE_INDEX,
    TRIM_NAMES,
    TrimError,
    closed_loop_model,
    frame_action,
    trim_point,
)
from quadgen.io.inputs import InputError
from quadgen.model import layout
from quadgen.model.params import load_params, params_from_dict


@pytest.fixture(scope="module")
def trims(params):
    return {name: trim_point(name, params) for name in TRIM_NAMES}


# --------------------------------------------------------------------------------------------------
# Trim points


@pytest.mark.parametrize("motor_tau_s, feedforward", [(0.0, False), (0.05, False), (0.0, True)])
def test_trims_are_relative_equilibria_of_the_nonlinear_loop(params, trims, motor_tau_s, feedforward):
    """Fly the nonlinear discrete closed loop from each trim with the reference advanced along the
    manoeuvre (r_k = g^k r*): the state must stay on s_k = g^k s* (one second, 400 steps); also with a
    motor lag (motor states) and with the manoeuvre's feed-forward in the reference."""
    for name in TRIM_NAMES:
        tp = trims[name] if motor_tau_s == 0 and not feedforward else trim_point(
            name, params, motor_tau_s=motor_tau_s, feedforward=feedforward)
        model = closed_loop_model(params, motors=tp.has_motors)
        assert len(tp.s) == (20 if motor_tau_s else 16) and tp.residual < 1e-11
        s, r = tp.s, tp.ref
        for k in range(1, 401):
            s = np.asarray(model.step(s, r, tp.gains, tp.lag)[0]).ravel()
            _, r = tp.advance(k)
        want, _ = tp.advance(400)
        assert np.max(np.abs(s - want)) < 1e-8, (name, np.max(np.abs(s - want)))


def test_trim_flight_conditions(params, trims):
    v = 2 * math.pi * params.trajectory.radius_m / params.trajectory.circle_s   # 2.2-2.3 m/s by default
    assert 2.0 < v < 2.5
    assert trims["forward"].spec.speed == trims["banked"].spec.speed == pytest.approx(v, rel=1e-12)
    hover, fwd, bank = trims["hover"], trims["forward"], trims["banked"]
    mg = params.vehicle.m * params.vehicle.g
    np.testing.assert_allclose(hover.thrusts, mg / 4, rtol=1e-12)
    np.testing.assert_allclose(hover.ref[list(POSE_INDEX)], [0, 0, -params.trajectory.altitude_m, 0], atol=1e-12)
    np.testing.assert_allclose(hover.ref[list(FF_INDEX)], 0.0, atol=0)     # no feed-forward by default
    # forward: north at v, level (no drag in the nominal plant), the reference leads the vehicle
    assert fwd.x[3] == pytest.approx(v, rel=1e-9)
    assert abs(fwd.x[6]) < 1e-9 and abs(fwd.x[7]) < 1e-9
    g = params.gains
    lead = v * (g.kP2_xy + g.kD_xy * g.kP1_xy) / (g.kP1_xy * g.kP2_xy)
    assert fwd.ref[0] - fwd.x[0] == pytest.approx(lead, rel=1e-3)
    # banked: the coordinated turn, bank atan(v^2 / (R g)), thrust m sqrt(g^2 + (v^2/R)^2)
    radius = params.trajectory.radius_m
    bank_want = math.atan(v**2 / (radius * params.vehicle.g))
    assert bank.x[6] == pytest.approx(bank_want, abs=1e-4)
    assert math.hypot(bank.x[3], bank.x[4]) == pytest.approx(v, rel=1e-4)
    total = params.vehicle.m * math.hypot(params.vehicle.g, v**2 / radius)
    assert float(np.sum(bank.thrusts)) == pytest.approx(total, rel=1e-4)
    psi_r = bank.ref[layout.REF.index("psi_r")]
    assert bank.x[8] == 0.0 and psi_r == pytest.approx(v / radius / g.kP1_psi, rel=1e-3)  # yaw lag
    for tp in trims.values():
        assert tp.residual < 1e-11


def test_forward_flight_with_rotor_drag_pitches_forward(params):
    """With linear rotor drag on (layout.DIST drag_xy) the forward trim tilts nose-down by
    atan(c v / g) and stays a relative equilibrium; without drag it is level (and dynamically hover)."""
    d = np.zeros(layout.N_DIST)
    d[layout.DIST.index("drag_xy")] = 0.3
    tp = trim_point("forward", params, d=d)
    v = tp.spec.speed
    assert tp.x[7] == pytest.approx(-math.atan(0.3 * v / params.vehicle.g), abs=1e-9)
    assert tp.residual < 1e-11 and linearize(tp, params).spectral_radius < 1


def test_closed_loop_is_equivariant_under_the_frame_motions(params):
    """F(g s, g r) = g F(s, r) for translations and rotations about the vertical (what the moving-frame
    trims rest on, including the outer-loop filter's shift by -k_P1,xy t)."""
    rng = np.random.default_rng(3)
    gains = params.gains.to_vector()
    for motors, lag in ((False, 1.0), (True, 0.05)):
        model = closed_loop_model(params, motors=motors)
        for _ in range(5):
            s = rng.normal(scale=0.2, size=model.n_s)
            s[2] -= 2.0
            if motors:
                s[16:] = 2.9 + rng.normal(scale=0.3, size=4)
            r = rng.normal(scale=0.5, size=layout.N_REF)
            r[layout.REF.index("z_r")] -= 2.0
            t, alpha = rng.normal(size=2), rng.normal()
            gs, gr = frame_action(s, r, t, alpha, gains[2])
            lhs = np.asarray(model.step(gs, gr, gains, lag)[0]).ravel()
            rhs, _ = frame_action(np.asarray(model.step(s, r, gains, lag)[0]).ravel(), r, t, alpha, gains[2])
            assert np.max(np.abs(lhs - rhs)) < 1e-12


def test_unreachable_trims_raise_clear_errors():
    steep = params_from_dict({"trajectory": {"circle_s": 5.0}})          # v = 8.8 m/s on R = 7 m: 48 deg
    with pytest.raises(TrimError, match="tilt limit"):
        trim_point("banked", steep)
    with pytest.raises(TrimError, match="tilt limit"):
        trim_point("banked", params_from_dict({"controller": {"tilt_max_deg": 3.0}}))
    weak = params_from_dict({"vehicle": {"Tmax": 2.95}})                 # 4 Tmax = 11.8 N < 11.80 N needed
    with pytest.raises(TrimError, match="4\\*Tmax"):
        trim_point("banked", weak)
    trim_point("hover", weak)                                            # hovering is still possible
    with pytest.raises(TrimError, match="unknown trim point"):
        trim_point("loop", weak)


# --------------------------------------------------------------------------------------------------
# CasADi jacobians against python-control's numerical linearisation


def _closed_loop_numeric(params):
    """One closed-loop step s -> F(s, r) evaluated numerically: the generated NumPy simulator when it is
    there (quadgen.sim.engine.backend "numpy", generated/python/quadgen_sim.py), else the CasADi registry."""
    d, noise, lag = np.zeros((1, layout.N_DIST)), np.zeros((1, 12)), np.ones((1, 1))
    try:
        from quadgen.sim.engine.backend import load_backend

        backend = load_backend("numpy", params)

        def step(s, r, gains):
            ctrl = np.r_[s[12:], np.zeros(len(layout.INTEGRATOR_STATE))][None]  # integrators held at 0
            out = backend.closed_loop_step(s[None, :12], np.zeros((1, 4)), ctrl, r[None], gains[None],
                                           d, noise, lag)
            return np.concatenate([np.asarray(out[0])[0], np.asarray(out[2])[0][:len(layout.FILTER_STATE)]])

        step(np.r_[np.zeros(12), np.zeros(4)], np.zeros(layout.N_REF), params.gains.to_vector())
        return step, "numpy"
    except Exception:  # noqa: BLE001 - any failure to load the generated code: fall back
        from quadgen.model import build

        fn = build(params)["closed_loop_step"]

        def step(s, r, gains):
            ctrl = np.r_[s[12:], np.zeros(len(layout.INTEGRATOR_STATE))]
            out = fn(s[:12], np.zeros(4), ctrl, r, gains, d[0], noise[0], 1.0)
            return np.concatenate([np.asarray(out[0]).ravel(), np.asarray(out[2]).ravel()[:len(layout.FILTER_STATE)]])

        return step, "casadi"


@pytest.mark.parametrize("name", TRIM_NAMES)
def test_casadi_jacobians_match_python_control_linearize(params, trims, name):
    tp = trims[name]
    step, _source = _closed_loop_numeric(params)
    t, alpha, kp1 = tp.translation, tp.rotation, tp.gains[2]

    def update(_t, s, u, _params):
        """Moving-frame update xi' = g^-1 F(xi, r) (for these trims g is a pure translation or a pure
        rotation, so g^-1 is the same motion reversed)."""
        s_next, _ = frame_action(step(s, u, tp.gains), u, (-t[0], -t[1]), -alpha, kp1)
        return s_next

    sys = control.NonlinearIOSystem(update, None, inputs=layout.N_REF, outputs=16, states=16, dt=tp.dt)
    # python-control differentiates forward, error eps/2 |f''|.  In the turn eq (10)'s phi_r ~ V_y / T
    # with T linear in the altitude error (dT/dz ~ 210 N/m) gives |f''| ~ 40: eps = 1e-6 would leave
    # 2e-5, so eps = 1e-8 (truncation 2e-7, round-off ~1e-8 * |F| ~ 1e-7).
    num = control.linearize(sys, tp.s, tp.ref, eps=1e-8)
    lin = linearize(tp, params)
    assert isinstance(lin.sys, control.StateSpace) and lin.sys.dt == pytest.approx(1 / 400)
    np.testing.assert_allclose(lin.A, num.A, atol=1e-6, rtol=0)
    np.testing.assert_allclose(lin.B, num.B, atol=1e-6, rtol=0)
    assert lin.spectral_radius < 1.0


def test_split_assembly_matches_the_full_jacobian(params, trims):
    """certify's A = G^-1 [[P_x E + P_T K_s,m], [K_s,ctrl], [K_s,m]] equals the closed-loop jacobian
    ``ab``, without and with motor states."""
    from quadgen.analysis.certify import BoxEvaluator

    for name in ("hover", "banked"):
        for tau in (0.0, 0.05):
            ev = BoxEvaluator(params, name, motor_tau_s=tau)
            tp = trims[name] if tau == 0 else trim_point(name, params, motor_tau_s=tau)
            k_s, k_r, _ = (np.asarray(v)[None] for v in ev.fns.ctrl(tp.s, tp.ref, tp.gains, tp.lag))
            a_mat, b_mat = ev.assemble(k_s, k_r)
            a_ref, b_ref, _ = ev.fns.ab(tp.s, tp.ref, tp.gains, tp.rotation, tp.lag)
            np.testing.assert_allclose(a_mat[0], np.asarray(a_ref), atol=1e-13)
            np.testing.assert_allclose(b_mat[0], np.asarray(b_ref), atol=1e-13)


# --------------------------------------------------------------------------------------------------
# Inner-loop poles against the analytic characteristic polynomials
#
# Per roll/pitch axis under exact feedback linearisation eta_dd = v (eq 12), with the rate error of
# eq (13) e = k_P1 (r - eta) - eta_dot and v = k_P2 e + D, D = k_D N s/(s+N) e:
#   s^2 eta = (k_P2 + k_D N s/(s+N)) (k_P1 r - (k_P1 + s) eta)
#   => s^2 (s+N) + (k_P2 (s+N) + k_D N s)(s + k_P1) = 0
#   => s^3 + (N + k_P2 + k_D N) s^2 + (k_P1 (k_P2 + k_D N) + k_P2 N) s + k_P1 k_P2 N = 0.
# Yaw has no derivative term: s^2 eta = k_P2 (k_P1 r - (k_P1 + s) eta) => s^2 + k_P2 s + k_P1 k_P2.
#
# Discrete loop, exactly.  Linearised at hover W = I, so the torque held over dt is I v held: the
# sampled plant is a double integrator with v held (zero-order hold), which RK4 integrates exactly:
#   eta_{k+1} = eta_k + dt eta_dot_k + dt^2/2 v_k,   eta_dot_{k+1} = eta_dot_k + dt v_k,
#   eta(z) = dt^2/2 (z+1)/(z-1)^2 v(z),   eta_dot(z) = dt/(z-1) v(z).
# The controller's backward-Euler filter (a = N dt, beta = 1/(1+a)): z_k = beta (z_{k-1} + a e_k),
# D_k = N (e_k - z_k) = N beta (e_k - z_{k-1}), so v = (c - d beta a/(z - beta)) e with
# c = k_P2 + k_D N beta, d = k_D N beta.  With e = -(k_P1 eta + eta_dot) (r = 0):
#   (z-1)^2 (z-beta) + [c (z-beta) - d beta a] [k_P1 dt^2/2 (z+1) + dt (z-1)] = 0      (roll, pitch)
#   (z-1)^2 + k_P2 [k_P1 dt^2/2 (z+1) + dt (z-1)] = 0                                  (yaw)


def _analytic_continuous(kp1, kp2, kd, n_f):
    return np.roots([1.0, n_f + kp2 + kd * n_f, kp1 * (kp2 + kd * n_f) + kp2 * n_f, kp1 * kp2 * n_f])


def _analytic_discrete(kp1, kp2, kd, n_f, dt):
    a = n_f * dt
    beta = 1.0 / (1.0 + a)
    c, d = kp2 + kd * n_f * beta, kd * n_f * beta
    p_plant = np.polymul([1.0, -1.0], [1.0, -1.0])
    plant_num = np.polyadd(kp1 * dt**2 / 2 * np.array([1.0, 1.0]), dt * np.array([1.0, -1.0]))
    ctrl_num = np.polyadd(c * np.array([1.0, -beta]), [-d * beta * a])
    return np.roots(np.polyadd(np.polymul(p_plant, [1.0, -beta]), np.polymul(ctrl_num, plant_num)))


def _analytic_yaw(kp1, kp2, dt=None):
    if dt is None:
        return np.roots([1.0, kp2, kp1 * kp2])
    plant_num = np.polyadd(kp1 * dt**2 / 2 * np.array([1.0, 1.0]), dt * np.array([1.0, -1.0]))
    return np.roots(np.polyadd([1.0, -2.0, 1.0], kp2 * plant_num))


def _match(got, want):
    """Largest distance between two root sets paired greedily (nearest unused root)."""
    got, want = list(np.asarray(got, complex)), np.asarray(want, complex)
    assert len(got) == len(want)
    worst = 0.0
    for w in want:
        j = int(np.argmin([abs(g - w) for g in got]))
        worst = max(worst, abs(got.pop(j) - w))
    return worst


def _gain_cases(params):
    return [params.gains.to_vector(), gains_from_action(params, np.ones(5)), gains_from_action(params, -np.ones(5)),
            gains_from_action(params, np.array([1.0, -1.0, -1.0, 1.0, 0.5]))]


def test_continuous_attitude_loop_matches_analytic_roots(params):
    n_f = params.controller.derivative_filter_N
    for k in _gain_cases(params):
        kp1a, kp1y, kp2a, kp2y, kda = k[5], k[6], k[7], k[8], k[9]
        want = np.concatenate([_analytic_continuous(kp1a, kp2a, kda, n_f)] * 2 + [_analytic_yaw(kp1y, kp2y)])
        for eta in (None, np.array([0.2, -0.1, 0.7])):       # exact feedback linearisation: any attitude
            att = continuous_attitude_loop(params, k, eta=eta)
            assert _match(np.linalg.eigvals(att.A), want) < 1e-6


def test_discrete_inner_loop_poles_match_exact_sampled_polynomial(params):
    dt, n_f = params.controller.dt, params.controller.derivative_filter_N
    for k in _gain_cases(params):
        tp = trim_point("hover", params, k)
        a_mat = linearize(tp, params).A
        kp1a, kp1y, kp2a, kp2y, kda = k[5], k[6], k[7], k[8], k[9]
        for angle, rate, filt in (("phi", "p", "zf_phi"), ("theta", "q", "zf_theta")):
            idx = [CL_STATE.index(angle), CL_STATE.index(rate), CL_STATE.index(filt)]
            got = np.linalg.eigvals(a_mat[np.ix_(idx, idx)])
            assert _match(got, _analytic_discrete(kp1a, kp2a, kda, n_f, dt)) < 1e-9
            # ... and close to the continuous roots mapped by z = exp(s dt).  Zero-order hold and the
            # backward-Euler filter are first-order accurate: |z - exp(s dt)| <= (|s| dt)^2 for the
            # dominant pair (|s| dt ~ 0.01 -> 1e-4).  The filter pole (|s| dt ~ 0.46, N dt = 0.25)
            # is only within 0.1 (backward Euler maps -N to 1/(1+N dt), not exp(-N dt)).
            cont = _analytic_continuous(kp1a, kp2a, kda, n_f)
            for s_c in cont:
                z_c = np.exp(s_c * dt)
                err = np.min(np.abs(got - z_c))
                bound = (abs(s_c) * dt) ** 2 if abs(s_c) * dt < 0.1 else 0.1
                assert err <= bound, (s_c, err, bound)
        idx = [CL_STATE.index("psi"), CL_STATE.index("r")]
        got = np.linalg.eigvals(a_mat[np.ix_(idx, idx)])
        assert _match(got, _analytic_yaw(kp1y, kp2y, dt)) < 1e-9
        for s_c in _analytic_yaw(kp1y, kp2y):
            assert np.min(np.abs(got - np.exp(s_c * dt))) <= (abs(s_c) * dt) ** 2


def test_modes_map_discrete_poles_to_damping_and_frequency():
    dt = 0.0025
    s_true = np.array([-2.0 + 3.0j, -2.0 - 3.0j, -50.0])
    z = np.exp(s_true * dt)
    s, wn, zeta = discrete_to_continuous(z, dt)
    np.testing.assert_allclose(s, s_true, atol=1e-9)
    np.testing.assert_allclose(wn, np.abs(s_true))
    np.testing.assert_allclose(zeta, [2 / math.sqrt(13)] * 2 + [1.0])
    a_mat = np.diag(z.real)
    a_mat[0, 1], a_mat[1, 0] = z[0].imag, -z[0].imag
    ms = modes(a_mat, dt, ("a", "b", "c"))
    assert {round(m.zeta, 9) for m in ms} == {round(2 / math.sqrt(13), 9), 1.0}


def test_continuous_plant_at_hover(params, trims):
    plant = continuous_plant(trims["hover"], params)
    assert plant.A.shape == (12, 12) and plant.B.shape == (12, 4)
    np.testing.assert_allclose(np.linalg.eigvals(plant.A), 0.0, atol=1e-12)   # rigid body: integrators
    # vertical: more thrust on every motor accelerates up (negative z_dd in NED)
    assert np.all(plant.B[5] < 0)


# --------------------------------------------------------------------------------------------------
# Loops cut at the plant input


@pytest.mark.parametrize("name", ["hover", "banked"])
def test_loop_cut_reconnects_to_the_closed_loop(params, trims, name):
    tp = trims[name]
    a_cl = linearize(tp, params).A
    for ch in CHANNELS:
        a_o, b_o, c_o = loop_state_space(tp, params, ch)
        np.testing.assert_allclose(a_o + b_o @ c_o, a_cl, atol=1e-13)


@pytest.mark.parametrize("name", ["hover", "banked"])
def test_vectorised_margins_match_python_control(params, trims, name):
    tp = trims[name]
    ref = all_loop_margins(tp, params)          # control.stability_margins on a dense FRD + Nyquist point
    abc = [loop_state_space(tp, params, ch) for ch in CHANNELS]
    a_o = np.stack([m[0] for m in abc])
    b_o = np.stack([m[1][:, 0] for m in abc])
    c_o = np.stack([m[2][0] for m in abc])
    direct = batch_margins(StateSpaceLoops(a_o, b_o, c_o), tp.dt)
    a_cl = linearize(tp, params).A
    modal = batch_margins(ClosedLoopModalLoops(a_cl[None], b_o[None], c_o[None]), tp.dt)
    for j, ch in enumerate(CHANNELS):
        m = ref[ch]
        for got in (direct, modal):
            assert got.upper_db[j] == pytest.approx(m.upper_gain_margin_db, abs=1e-3)
            assert got.lower_db[j] == pytest.approx(m.lower_gain_margin_db, abs=1e-3)
            assert got.pm_deg[j] == pytest.approx(m.phase_margin_deg, abs=1e-3)
            assert got.w_pm[j] == pytest.approx(m.w_gain_crossover_rad_s, rel=1e-4)
    # the Nyquist-frequency gain margin is 1 / |L(-1)|, L real there
    loop = loop_transfer(tp, params, "roll")
    l_nyq = complex(loop(-1.0))
    assert abs(l_nyq.imag) < 1e-12 and l_nyq.real < 0
    assert ref["roll"].upper_gain_margin_db == pytest.approx(-20 * math.log10(abs(l_nyq.real)), abs=1e-9)


def test_manual_gain_margins_at_hover(params, trims):
    m = all_loop_margins(trims["hover"], params)
    for ch in ("roll", "pitch"):
        assert m[ch].upper_gain_margin_db > 6.0 and m[ch].lower_gain_margin_db > 6.0
        assert m[ch].phase_margin_deg > 45.0
    assert m["roll"].upper_gain_margin_db == pytest.approx(m["pitch"].upper_gain_margin_db, abs=1e-9)  # Ixx = Iyy
    assert m["yaw"].phase_margin_deg > 45.0 and math.isinf(m["yaw"].lower_gain_margin_db)


# --------------------------------------------------------------------------------------------------
# Figures and CLI


def test_figures_are_written_atomically(params, trims, tmp_path):
    from quadgen.analysis.linear_plots import write_figures

    tp = trims["hover"]
    lin = linearize(tp, params)
    loops = {ch: loop_transfer(tp, params, ch) for ch in CHANNELS}
    paths = write_figures(tmp_path / "figs", lin, loops, all_loop_margins(tp, params),
                          continuous_attitude_loop(params))
    assert len(paths) == 4
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(f.name for f in (tmp_path / "figs").iterdir()) == sorted(p.name for p in paths)  # no temp files


def test_parse_action():
    np.testing.assert_allclose(parse_action("1,-1,0.5,0,-0.25"), [1, -1, 0.5, 0, -0.25])
    for bad, msg in (("1,2,3", "5 comma-separated"), ("1,0,0,0,nan", "finite"), ("1,0,0,0,inf", "finite"),
                     ("1.5,0,0,0,0", "outside it: kP1_att = 1.5"), ("a,b,c,d,e", "numbers")):
        with pytest.raises(InputError, match=msg):
            parse_action(bad)


def _gains_toml(params, **changes) -> str:
    """A gains file setting every gain of the paper's controller (the ten of table 4), with ``changes``."""
    values = {n: getattr(params.gains, n) for n in layout.GAINS if n not in layout.INTEGRAL_GAINS}
    values.update(changes)
    return "[gains]\n" + "".join(f"{k} = {v!r}\n" for k, v in values.items())


def test_gains_file(params, tmp_path):
    good = tmp_path / "g.toml"
    good.write_text(_gains_toml(params, kP1_att=5.0, kD_att=0.6, kP1_xy=0.7))
    k = load_gains_file(good, params)
    assert k[layout.GAINS.index("kP1_att")] == 5.0 and k[layout.GAINS.index("kP1_xy")] == 0.7
    assert k[layout.GAINS.index("kP2_att")] == params.gains.kP2_att
    for text, msg in ((_gains_toml(params, kP1_att=6.0), "outside the gain law's box"),
                      (_gains_toml(params, kD_att=0.1), "outside the gain law's box"),
                      (_gains_toml(params, kP2_z=500.0), "kP2_z = 500, ratio 25.25 is outside the plausible"),
                      (_gains_toml(params) + "k_bogus = 1.0\n", "unknown key 'gains.k_bogus'"),
                      (_gains_toml(params, kP2_z=-1.0), "positive"),
                      (_gains_toml(params, kP2_z="x"), "must be a number"),
                      ("[gains]\nkP1_att = 5.0\n", "sets 1 of the 10 gains"),
                      ("kP1_att = 4.0\n", r"\[gains\]"),
                      ("[gains\n", "not valid TOML")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(InputError, match=msg):
            load_gains_file(bad, params)
    bad.write_text(_gains_toml(params, kP1_att=6.0))
    assert load_gains_file(bad, params, force=True)[layout.GAINS.index("kP1_att")] == 6.0  # --force


def test_linearize_cli_json(capsys):
    assert linearize_main(["--at", "hover", "--action", "-1,0,0,0,0", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["stable"] and rep["spectral_radius"] < 1
    assert rep["gains"]["kP1_att"] == pytest.approx(4.0 * 0.6)
    assert set(rep["margins"]) == set(CHANNELS)
    assert len(rep["modes"]) == 16


def test_linearize_cli_text_and_plots(tmp_path, capsys):
    assert linearize_main(["--at", "banked", "--plot", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "spectral radius" in out and "roll" in out
    assert (tmp_path / "bode_banked.png").exists()


@pytest.mark.parametrize("argv, msg", [
    (["--action", "1,2"], "5 comma-separated"),
    (["--action", "0,0,0,0,nan"], "finite"),
    (["--action", "0,0,0,0,1.01"], "outside it"),
    (["--at", "loop"], "invalid choice"),
    (["--gains", "missing.toml"], "not found"),
    (["--action", "0,0,0,0,0", "--gains", "x.toml"], "not both"),
])
def test_linearize_cli_bad_input(argv, msg, capsys):
    assert linearize_main(argv) == 2
    assert msg in capsys.readouterr().err


def test_linearize_cli_gains_file(tmp_path, capsys):
    good = tmp_path / "tuned.toml"
    good.write_text(_gains_toml(load_params(), kP1_att=5.2, kP2_psi=4.0))
    assert linearize_main(["--gains", str(good), "--at", "forward", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["gains"]["kP1_att"] == 5.2 and rep["gains"]["kP2_psi"] == 4.0 and rep["at"] == "forward"
    bad = tmp_path / "wild.toml"
    bad.write_text(_gains_toml(load_params(), kP2_att=20.0))
    assert linearize_main(["--gains", str(bad)]) == 2
    assert "outside the gain law's box" in capsys.readouterr().err


def test_linearize_cli_unreachable_trim(tmp_path, capsys):
    p = tmp_path / "steep.toml"
    p.write_text("[trajectory]\ncircle_s = 5.0\n")
    assert linearize_main(["--at", "banked", "--params", str(p)]) == 2
    assert "tilt limit" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nm = -1\n")
    assert linearize_main(["--params", str(bad)]) == 2
    assert "must be positive" in capsys.readouterr().err


def test_jacobian_functions_are_cached(params):
    assert jacobian_functions(params) is jacobian_functions(params)
    assert jacobian_functions(params, motors=True) is not jacobian_functions(params)
