"""Disturbance blocks (Dryden, gusts, GPS, lag) and the per-vehicle-seeded DisturbanceProcess."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from quadgen.model import layout
from quadgen.model.motor import motor_lag_factor
from quadgen.sim.conditions import disturbances as dist
from quadgen.sim.conditions.disturbance_process import DisturbanceProcess
from quadgen.sim.conditions.disturbances import Gust
from quadgen.sim.conditions.scenario_config import ScenarioConfig, ScenarioError
from quadgen.sim.conditions.scenarios import get_scenario, scenario_names

DT = 1.0 / 400.0


def run_process(proc: DisturbanceProcess, steps: int, altitude=2.0, airspeed=3.0, t0: float = 0.0):
    n = proc.num_envs
    alt, spd = np.full(n, altitude), np.full(n, airspeed)
    d, noise = np.empty((steps, n, layout.N_DIST)), np.empty((steps, n, 12))
    for k in range(steps):
        dk, nk, lag = proc.step(t0 + k * proc.dt, alt, spd)
        d[k], noise[k] = dk, nk
    return d, noise, lag.copy()


# ------------------------------------------------------------------------------------ Dryden


def test_dryden_scales_match_mil_f_8785c():
    h_ft = 100.0
    lengths, sigmas = dist.dryden_scales(np.array([h_ft * dist.FT]), 10.0)
    den = 0.177 + 0.000823 * h_ft
    np.testing.assert_allclose(lengths[0], np.array([h_ft / den**1.2, h_ft / den**1.2, h_ft]) * dist.FT)
    np.testing.assert_allclose(sigmas[0], [1.0 / den**0.4, 1.0 / den**0.4, 1.0])       # sigma_w = 0.1 W20
    low, _ = dist.dryden_scales(np.array([0.0, -5.0]), 5.0)                           # clamped at 10 ft
    np.testing.assert_allclose(low[:, 2], dist.DRYDEN_MIN_ALTITUDE_M)


def _long_dryden(n: int, dt: float, steps: int, altitude: float, airspeed: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    dr = dist.DrydenTurbulence(n, dt)
    dr.reset(rng.standard_normal((n, 5)))
    alt, spd = np.full(n, altitude), np.full(n, airspeed)
    k = 500
    return np.concatenate([dr.run(alt, spd, 5.0, rng.standard_normal((k, n, 5))) for _ in range(steps // k)])


def test_dryden_variance_and_autocorrelation():
    """Long run: std ~ sigma; autocorrelation at one correlation time T = L/V is e^-1 (u) and
    e^-1 / 2 (v, w), the MIL-F-8785C spectra; exact at any dt/T, so a coarse dt is fine here."""
    altitude, airspeed, dt = 10.0, 10.0, 0.01
    lengths, sigmas = dist.dryden_scales(np.array([altitude]), 5.0)
    w = _long_dryden(64, dt, 20000, altitude, airspeed)        # 64 vehicles x 200 s
    np.testing.assert_allclose(w.reshape(-1, 3).std(axis=0), sigmas[0], rtol=0.04)
    for ch, expected in ((0, math.exp(-1)), (1, 0.5 * math.exp(-1)), (2, 0.5 * math.exp(-1))):
        lag = int(round(lengths[0, ch] / airspeed / dt))
        y = w[:, :, ch]
        r = np.mean(y[lag:] * y[:-lag]) / np.mean(y * y)
        assert r == pytest.approx(expected, abs=0.04), ch


def test_dryden_exact_for_coarse_steps():
    """Exact discretisation: stationary variance is kept even at dt = T_w."""
    altitude, airspeed = 3.048, 3.048           # T_w = 1 s
    w = _long_dryden(256, 1.0, 2000, altitude, airspeed, seed=3)
    _, sigmas = dist.dryden_scales(np.array([altitude]), 5.0)
    np.testing.assert_allclose(w[:, :, 2].std(), sigmas[0, 2], rtol=0.03)


def test_dryden_scan_equals_step_by_step():
    rng = np.random.default_rng(5)
    z0, xi = rng.standard_normal((3, 5)), rng.standard_normal((37, 3, 5))
    alt, spd, head = np.array([2.0, 20.0, 200.0]), np.array([0.2, 3.0, 15.0]), np.array([0.0, 1.0, -2.0])
    a, b = dist.DrydenTurbulence(3, DT), dist.DrydenTurbulence(3, DT)
    a.reset(z0)
    b.reset(z0)
    block = a.run(alt, spd, 5.0, xi, head)
    single = np.concatenate([b.run(alt, spd, 5.0, xi[k:k + 1], head) for k in range(37)])
    np.testing.assert_allclose(block, single, atol=1e-13)
    np.testing.assert_allclose(a.z, b.z, atol=1e-13)


def test_wind_axes_to_ned():
    uvw = np.array([[[1.0, 0.0, 0.5], [1.0, 0.0, 0.5]]])
    ned = dist.wind_axes_to_ned(uvw, np.array([0.0, math.pi / 2]))
    np.testing.assert_allclose(ned[0], [[1.0, 0.0, 0.5], [0.0, 1.0, 0.5]], atol=1e-15)


# ----------------------------------------------------------------------- gusts, GPS, lag, noise


def test_gust_is_one_minus_cosine():
    g = Gust(amplitude_mps=3.0, start_s=10.0, duration_s=2.0, direction_ned=(0.0, 2.0, 0.0))
    t = np.array([9.0, 10.0, 10.5, 11.0, 11.5, 12.0, 13.0])
    np.testing.assert_allclose(g.shape(t), [0.0, 0.0, 0.5, 1.0, 0.5, 0.0, 0.0], atol=1e-15)
    v = g.velocity(t)
    np.testing.assert_allclose(v[3], [0.0, 3.0, 0.0])                    # peak in the middle, unit direction
    fine = g.velocity(np.linspace(9, 13, 4001))
    assert np.max(np.linalg.norm(fine, axis=1)) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="duration_s"):
        Gust(1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="direction_ned"):
        Gust(1.0, 0.0, 1.0, (0.0, 0.0, 0.0))


def test_gust_field_scale_and_heading():
    field = dist.GustField([Gust(2.0, 1.0, 2.0, (1.0, 0.0, 0.0))], 2)
    field.set_vehicles(np.array([1.0, 0.5]), np.array([0.0, math.pi / 2]))
    out = np.zeros((1, 2, 3))
    assert field.add_to(np.array([2.0]), out)
    np.testing.assert_allclose(out[0], [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0]], atol=1e-15)
    assert not field.add_to(np.array([5.0, 6.0]), np.zeros((2, 2, 3)))


def test_gps_bias_and_random_walk():
    n, k = 4000, 400
    rng = np.random.default_rng(11)
    gps = dist.GpsError(n, DT, bias_std_m=(1.0, 1.0, 0.3), walk_m_sqrt_s=(0.05, 0.05, 0.03))
    gps.reset(rng.standard_normal((n, 3)))
    np.testing.assert_allclose(gps.bias.std(axis=0), [1.0, 1.0, 0.3], rtol=0.05)
    bias = gps.bias.copy()
    err = gps.run(rng.standard_normal((k, n, 3)))
    walk = err[-1]  # the origin is set at arming: the controller sees the walk only
    np.testing.assert_allclose(walk.std(axis=0), np.array([0.05, 0.05, 0.03]) * math.sqrt(k * DT), rtol=0.05)
    # with the origin in true coordinates the same draws give walk + bias
    true_origin = dist.GpsError(n, DT, bias_std_m=(1.0, 1.0, 0.3), walk_m_sqrt_s=(0.05, 0.05, 0.03),
                                origin_at_arming=False)
    rng = np.random.default_rng(11)
    true_origin.reset(rng.standard_normal((n, 3)))
    np.testing.assert_allclose(true_origin.run(rng.standard_normal((k, n, 3)))[-1], walk + bias, atol=1e-12)


def test_motor_lag_and_sensor_std():
    assert motor_lag_factor(DT, 0.0) == 1.0
    assert motor_lag_factor(DT, 0.025) == pytest.approx(1.0 - math.exp(-0.1))
    std = dist.sensor_noise_std()
    assert std.shape == (12,)
    assert std[layout.STATE.index("theta")] == dist.ATT_NOISE_RAD[1]
    assert std[layout.STATE.index("q")] == dist.RATE_NOISE_RPS[1]
    assert std[layout.STATE.index("vz")] == dist.VEL_NOISE_MPS[2]


# --------------------------------------------------------------------------------- scenarios


def test_scenario_registry():
    assert {"nominal", "drag_gyro", "wind", "sensor_noise", "gps_bias", "outdoor"} <= set(scenario_names())
    with pytest.raises(ScenarioError, match="valid names are nominal, drag_gyro"):
        get_scenario("storm")
    assert get_scenario("nominal").is_nominal
    outdoor = get_scenario("outdoor")
    assert outdoor.drag and outdoor.gyro and outdoor.turbulence and outdoor.gust and outdoor.mean_wind
    assert outdoor.sensor_noise and outdoor.gps and outdoor.motor_tau_s == dist.MOTOR_TAU_S
    with pytest.raises(ScenarioError, match="rotor drag is off"):
        ScenarioConfig(turbulence=True)
    with pytest.raises(ScenarioError, match="randomize"):
        ScenarioConfig(randomize=1.5)
    with pytest.raises(ScenarioError, match="valid fields"):
        get_scenario("wind").replace(speed=3)
    cfg = ScenarioConfig.from_dict({"drag": True, "gust": True, "gusts": [{"amplitude_mps": 1.0, "start_s": 1.0,
                                                                          "duration_s": 1.0}]})
    assert cfg.gusts == (Gust(1.0, 1.0, 1.0),)


def test_nominal_is_constant_zero():
    proc = DisturbanceProcess("nominal", 3, DT, [0, 1, 2])
    d, noise, lag = proc.step(0.0, np.zeros(3), np.zeros(3))
    assert d.shape == (3, layout.N_DIST) and noise.shape == (3, 12) and lag.shape == (3, 1)
    assert not d.any() and not noise.any() and np.all(lag == 1.0)
    assert not d.flags.writeable and not noise.flags.writeable
    assert proc.step(1.0, np.zeros(3), np.zeros(3))[0] is d          # the same constant array
    assert proc._episode_rngs == [] and proc._step_rngs == {}         # no generator, no draw
    proc.set_state(pickle.loads(pickle.dumps(proc.get_state())))


@pytest.mark.parametrize("name", scenario_names())
def test_every_scenario_steps(name):
    proc = DisturbanceProcess(name, 2, DT, [4, 5])
    d, noise, lag = run_process(proc, 300)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(noise)) and np.all(np.isfinite(lag))
    cfg = get_scenario(name)
    assert np.any(d[..., 3] != 0) == cfg.drag
    assert np.any(d[..., 5] != 0) == cfg.gyro
    assert np.any(d[..., 0:3] != 0) == cfg.has_wind
    assert np.any(noise != 0) == (cfg.sensor_noise or cfg.gps)
    assert np.any(noise[..., 3:] != 0) == cfg.sensor_noise      # GPS touches position only
    assert np.all(lag < 1.0) == bool(cfg.motor_tau_s)      # None (the vehicle's, 0 here) or 0: no lag


def test_drag_gyro_and_lag_values():
    d, _, _ = run_process(DisturbanceProcess("drag_gyro", 1, DT, [0]), 2)
    expected = [0, 0, 0, dist.ROTOR_DRAG_XY, dist.ROTOR_DRAG_Z, dist.ROTOR_INERTIA, 0, 0, 0, 0, 0, 0, 0]
    np.testing.assert_array_equal(d[0, 0], expected)
    _, _, lag = run_process(DisturbanceProcess("motor_lag", 1, DT, [0]), 2)
    assert lag[0, 0] == pytest.approx(1.0 - math.exp(-DT / dist.MOTOR_TAU_S))


def test_gust_in_the_process():
    cfg = ScenarioConfig(drag=True, mean_wind=True, mean_wind_ned=(1.0, 0.0, 0.0), gust=True,
                         gusts=(Gust(2.0, 1.0, 1.0, (0.0, 1.0, 0.0)),))
    d, _, _ = run_process(DisturbanceProcess(cfg, 1, DT, [0]), 1000)
    wind = d[:, 0, 0:3]
    np.testing.assert_allclose(wind[int(1.5 / DT)], [1.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(wind[int(0.5 / DT)], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(wind[int(2.2 / DT)], [1.0, 0.0, 0.0])


def test_sensor_noise_statistics():
    proc = DisturbanceProcess("sensor_noise", 8, DT, range(8))
    _, noise, _ = run_process(proc, 4000)
    flat = noise.reshape(-1, 12)
    std = dist.sensor_noise_std()
    # attitude and rates: white
    np.testing.assert_allclose(flat[:, 6:].std(axis=0), std[6:], rtol=0.05)
    np.testing.assert_allclose(flat[:, 6:].mean(axis=0), 0.0, atol=0.05 * std.max())
    # position and velocity estimate errors: Gauss-Markov, same std (fewer independent samples)
    np.testing.assert_allclose(flat[:, :6].std(axis=0), std[:6], rtol=0.25)
    lag = int(round(dist.ESTIMATE_CORR_S / DT))
    x = noise[:, :, 0]  # (steps, vehicles) north position error
    rho = np.mean(x[lag:] * x[:-lag]) / np.mean(x * x)
    assert abs(rho - np.exp(-1.0)) < 0.15, rho
    w = noise[:, :, 6]
    assert abs(np.mean(w[1:] * w[:-1]) / np.mean(w * w)) < 0.05  # attitude noise uncorrelated


def test_per_vehicle_seed_reproducibility():
    """Vehicle with seed 7 gives the same disturbances alone and as vehicle 13 of 20 (other N, so
    other chunk sizes of the per-step draws), for the outdoor scenario."""
    seeds = list(range(100, 120))
    seeds[13] = 7
    alone = DisturbanceProcess("outdoor", 1, DT, [7])
    group = DisturbanceProcess("outdoor", 20, DT, seeds)
    assert alone._chunk_steps != group._chunk_steps
    d1, n1, l1 = run_process(alone, 2500)
    d20, n20, l20 = run_process(group, 2500)
    np.testing.assert_array_equal(d1[:, 0], d20[:, 13])
    np.testing.assert_array_equal(n1[:, 0], n20[:, 13])
    np.testing.assert_array_equal(l1[0], l20[13])
    # Different seeds differ.
    assert not np.allclose(d20[:, 0, 0:3], d20[:, 1, 0:3])
    assert not np.allclose(n20[:, 0], n20[:, 1])
    # Same seed, new process: identical.
    d1b, n1b, _ = run_process(DisturbanceProcess("outdoor", 1, DT, [7]), 2500)
    np.testing.assert_array_equal(d1, d1b)
    np.testing.assert_array_equal(n1, n1b)


def test_parts_have_independent_streams():
    """Switching sensor noise on leaves the turbulence realisation as it was."""
    base = ScenarioConfig(drag=True, turbulence=True)
    d_a, _, _ = run_process(DisturbanceProcess(base, 2, DT, [3, 4]), 500)
    d_b, n_b, _ = run_process(DisturbanceProcess(base.replace(sensor_noise=True), 2, DT, [3, 4]), 500)
    np.testing.assert_array_equal(d_a, d_b)
    assert np.any(n_b != 0)


def test_reset_continues_or_restarts():
    proc = DisturbanceProcess("outdoor", 2, DT, [10, 11])
    d1, n1, _ = run_process(proc, 400)
    proc.reset()
    d2, n2, _ = run_process(proc, 400)
    assert not np.allclose(n1, n2)                    # a new episode
    proc.reset(seeds=[10, 11])
    d3, n3, _ = run_process(proc, 400)
    np.testing.assert_array_equal(d1, d3)              # the first episode again
    np.testing.assert_array_equal(n1, n3)


def test_checkpoint_round_trip():
    proc = DisturbanceProcess("outdoor", 3, DT, [1, 2, 3], block_steps=40)
    run_process(proc, 1234)                            # mid-block and mid-chunk
    state = pickle.loads(pickle.dumps(proc.get_state()))
    d_ref, n_ref, _ = run_process(proc, 3000, t0=1234 * DT)
    other = DisturbanceProcess("outdoor", 3, DT, [9, 9, 9], block_steps=40)
    other.set_state(state)
    d, n, _ = run_process(other, 3000, t0=1234 * DT)
    np.testing.assert_array_equal(d, d_ref)
    np.testing.assert_array_equal(n, n_ref)
    with pytest.raises(ScenarioError, match="scenario"):
        DisturbanceProcess("wind", 3, DT, [1, 2, 3], block_steps=40).set_state(state)


def test_domain_randomisation():
    cfg = get_scenario("drag_gyro").replace(randomize=0.3)
    proc = DisturbanceProcess(cfg, 64, DT, range(64))
    d, _, _ = run_process(proc, 1)
    drag = d[0, :, 3]
    assert np.all(drag >= 0.7 * dist.ROTOR_DRAG_XY) and np.all(drag <= 1.3 * dist.ROTOR_DRAG_XY)
    assert drag.std() > 0.05 * dist.ROTOR_DRAG_XY
    proc.reset()
    assert not np.array_equal(run_process(proc, 1)[0][0, :, 3], drag)


def test_step_state_derives_altitude_and_airspeed():
    a = DisturbanceProcess("wind", 2, DT, [1, 2])
    b = DisturbanceProcess("wind", 2, DT, [1, 2])
    x = np.zeros((2, 12))
    x[:, 2] = [-2.0, -8.0]                         # NED: 2 m and 8 m up
    x[:, 3:6] = [[1.0, 0.0, 0.0], [0.0, 3.0, 1.0]]
    rel = x[:, 3:6] - a.mean_wind_ned
    for k in range(100):
        da, na, _ = a.step_state(k * DT, x)
        db, nb, _ = b.step(k * DT, -x[:, 2], np.linalg.norm(rel, axis=1))
        np.testing.assert_array_equal(da, db)
        np.testing.assert_array_equal(na, nb)


def test_seed_validation():
    with pytest.raises(ScenarioError, match="expected 2 per-vehicle seeds"):
        DisturbanceProcess("wind", 2, DT, [1])
    with pytest.raises(ScenarioError, match="num_envs"):
        DisturbanceProcess("wind", 0, DT, [])
