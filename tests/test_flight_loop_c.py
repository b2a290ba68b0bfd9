"""The generated C flight loop (generated/c/host/quadgen_flight.c, quadgen/sim/engine/flight_loop.py) flies what
the loop in Python over ``closed_loop_step`` flies, bit for bit: every scenario kind (constant,
random, turbulence, gusts), a tail of n % 4 vehicles, per-vehicle plants and references, disturbance
blocks that split an agent step, the OpenMP and the scalar builds, whole episodes per call; and the
NumPy backend flies the same flight within the stated bound."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadgen.codegen import cbuild
from quadgen.model import layout, load_params
from quadgen.sim.conditions.disturbance_process import DisturbanceProcess
from quadgen.sim.conditions.scenario_config import ScenarioError
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.engine import backend as backend_mod
from quadgen.sim.engine.backend import CBackend, load_backend
from quadgen.sim.engine.controller_log import ControllerLog
from quadgen.sim.engine.flight_loop import CFlightLoop, Records
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import GainTuningVecEnv, make_flight

PARAMS = load_params()
FIELDS = ("obs", "e_eta", "err_norm", "x", "ref", "saturated", "thrust")


@pytest.fixture(scope="module")
def c_backend() -> CBackend:
    return load_backend("c", PARAMS)


def _pair(scenario, n, backend, trajectory="paper", **kw):
    """Two flights of the same seeds, the C loop and the Python loop."""
    c, py = (make_flight(PARAMS, scenario, trajectory, n, backend, **kw) for _ in range(2))
    py.loop = "python"
    return c, py


def _same(a, b, where: str) -> None:
    for name in FIELDS:
        u, v = getattr(a, name), getattr(b, name)
        assert u.shape == v.shape, (where, name)
        assert np.array_equal(u, v, equal_nan=True), f"{where}: {name} differs by {np.nanmax(np.abs(u - v)):.3g}"


def _gains(flight, rng, steps):
    """A changing gain schedule (what an agent does): one random action per agent step."""
    return [flight.gains_for_action(rng.uniform(-1, 1, (flight.num_envs, layout.N_TUNED))) for _ in range(steps)]


@pytest.mark.parametrize(("scenario", "n"), [("nominal", 1), ("outdoor", 1), ("outdoor", 6), ("wind", 16),
                                             ("sensor_noise", 3), ("gps_walk", 4), ("motor_lag", 5),
                                             ("drag_gyro", 2)])
def test_agent_step_in_c_equals_the_python_loop(scenario, n, c_backend):
    """Over the first 25 s (take-off, the gusts at 17.5 s, turbulence blocks), with the gains changing
    every agent step: every output of every agent step identical."""
    c, py = _pair(scenario, n, c_backend)
    seeds = list(range(100, 100 + n))
    _same(c.reset(seeds), py.reset(seeds), "reset")
    for k, g in enumerate(_gains(c, np.random.default_rng(n), 500)):
        _same(c.agent_step(g), py.agent_step(g), f"{scenario} step {k}")
    assert np.array_equal(c.x, py.x) and np.array_equal(c.motors, py.motors) and np.array_equal(c.ctrl, py.ctrl)
    assert c.k == py.k == 500 * c.k_per_agent


def test_gusts_without_turbulence(c_backend):
    """Gusts alone (wind varies, nothing random): segments of a block, no draw."""
    scen = dataclasses.replace(get_scenario("nominal"), name="gusts_only", gust=True, drag=True)
    c, py = _pair(scen, 3, c_backend)
    _same(c.reset([1, 2, 3]), py.reset([1, 2, 3]), "reset")
    g = np.tile(c.manual_gains, (3, 1))
    for k in range(450):
        _same(c.agent_step(g), py.agent_step(g), f"step {k}")


def test_blocks_that_split_agent_steps(c_backend):
    """Disturbance blocks of 30 controller steps end inside agent steps of 20: the C loop continues an
    agent step over two calls (phase and saturation count carried)."""
    c, py = _pair("outdoor", 5, c_backend)
    for f in (c, py):
        f.disturbance = DisturbanceProcess(f.scenario, 5, f.dt, list(range(5)), block_steps=30)
    _same(c.reset(list(range(5))), py.reset(list(range(5))), "reset")
    for k, g in enumerate(_gains(c, np.random.default_rng(0), 60)):
        _same(c.agent_step(g), py.agent_step(g), f"step {k}")


def test_per_vehicle_plant_and_reference(c_backend):
    """The two-call step of a plant that differs from the model (one P per vehicle) and one reference
    table per vehicle."""
    n = 6
    c, py = _pair("outdoor", n, c_backend)
    rng = np.random.default_rng(5)
    P = np.tile(PARAMS.to_vector(), (n, 1)) * rng.uniform(0.8, 1.2, (n, layout.N_PARAMS))
    table = np.repeat(c.ref_table[:, None, :], n, axis=1) + rng.uniform(-1, 1, (1, n, layout.N_REF)) * 0.2
    for f in (c, py):
        f.set_plant(P)
        f.set_reference_table(table)
    assert c.mismatch
    _same(c.reset(list(range(n))), py.reset(list(range(n))), "reset")
    for k, g in enumerate(_gains(c, rng, 120)):
        _same(c.agent_step(g), py.agent_step(g), f"step {k}")


def test_randomised_training_environment(c_backend):
    """The vector environment of domain-randomised training (plants, references, disturbance
    magnitudes drawn per vehicle and episode) and the paired reward's reference vehicles."""
    table = {"scenario": "outdoor", "part_probability": 0.5, "magnitude": [0.5, 1.5], "motor_tau_s": [0.0, 0.05],
             "mass": [-0.2, 0.2], "trajectories": ["paper", "circle"], "radius_m": [2.0, 8.0]}
    envs = [GainTuningVecEnv(8, "nominal", PARAMS, c_backend, seed=3, reward="paired_squared_error",
                             randomize=table) for _ in range(2)]
    for f in (envs[1].flight, envs[1].reference):
        f.loop = "python"
    obs = [e.reset(seed=3)[0] for e in envs]
    assert np.array_equal(*obs)
    rng = np.random.default_rng(1)
    for _ in range(300):
        a = rng.uniform(-1, 1, (8, layout.N_TUNED))
        out = [e.step(a) for e in envs]
        for u, v in zip(out[0][:4], out[1][:4], strict=True):
            assert np.array_equal(u, v)


@pytest.mark.parametrize("scenario", ["nominal", "outdoor"])
def test_whole_episode_with_held_gains(scenario, c_backend):
    """runner.fly with fixed gains flies the episode through agent_steps (one C call for nominal, one per
    block outdoors): the log equals the Python loop's."""
    c, py = _pair(scenario, 2, c_backend)
    gains = c.gains_for_action(np.array([[0.3, -0.2, 0.5, 0.1, -0.4], [-0.6, 0.2, 0.0, 0.3, 0.2]]))
    a, b = fly(c, [7, 8], gains=gains), fly(py, [7, 8], gains=gains)
    for name in ("x", "ref", "err_norm", "gains", "thrust", "saturated"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert c.done and c.k == py.k


def test_agent_steps_in_pieces_equal_one_call(c_backend):
    """agent_steps(g, m) is m agent steps: split anyhow, the same results as agent_step one by one."""
    c, py = _pair("outdoor", 3, c_backend)
    g = np.tile(c.manual_gains, (3, 1))
    c.reset([0, 1, 2])
    py.reset([0, 1, 2])
    got = c.agent_steps(g, 7) + c.agent_steps(g, 1) + c.agent_steps(g, 12)
    for k, res in enumerate(got):
        _same(res, py.agent_step(g), f"step {k}")
    with pytest.raises(ValueError, match="count"):
        c.agent_steps(g, c.episode_steps)
    with pytest.raises(ValueError, match="count"):
        c.agent_steps(g, 0)


def test_wrapped_backends_take_the_python_loop(c_backend):
    """A backend wrapper (the controller log) sees every controller step: no C loop; same flight."""
    log = ControllerLog(c_backend, PARAMS.controller.dt)
    wrapped = make_flight(PARAMS, "outdoor", "paper", 1, log)
    plain = make_flight(PARAMS, "outdoor", "paper", 1, c_backend)
    assert wrapped._c_loop() is None and plain._c_loop() is not None
    a, b = fly(wrapped, [4]), fly(plain, [4])
    assert len(log) == plain.k and np.array_equal(a.x, b.x) and np.array_equal(a.err_norm, b.err_norm)


def test_numpy_backend_flies_the_same_flight(c_backend):
    """Same seed, same flight on the NumPy backend (the readable reference, its own loop in Python): the
    disturbance draws are the same numbers; the arithmetic is the same IEEE operations but NumPy's own
    sin/cos may differ from the C library's in the last bit (on the reference machine they do not),
    which over a 45 s outdoor flight stays below 1e-9 m and 1e-9 rad.  20 vehicles: NumPy's array path."""
    seeds = list(range(11, 31))
    c = make_flight(PARAMS, "outdoor", "paper", 20, c_backend)
    npy = make_flight(PARAMS, "outdoor", "paper", 20, "numpy")
    a, b = fly(c, seeds), fly(npy, seeds)
    assert np.abs(a.x[..., 0:3] - b.x[..., 0:3]).max() < 1e-9
    assert np.abs(a.x[..., 6:9] - b.x[..., 6:9]).max() < 1e-9
    assert np.abs(a.err_norm - b.err_norm).max() < 1e-9


@pytest.mark.skipif(not cbuild.openmp_available(cbuild.find_compiler()), reason="no OpenMP compiler")
def test_openmp_build_equals_one_thread(c_backend):
    """Threads over blocks of vehicles (each block from the first step to the last; batches of
    QUADGEN_FLIGHT_OMP_MIN_BATCH = 256 vehicles or more): the same numbers."""
    n = 300
    one = make_flight(PARAMS, "outdoor", "paper", n, c_backend)
    two = make_flight(PARAMS, "outdoor", "paper", n, load_backend("c", PARAMS, threads=2))
    seeds = list(range(n))
    _same(one.reset(seeds), two.reset(seeds), "reset")
    g = np.tile(one.manual_gains, (n, 1))
    for k in range(10):
        _same(one.agent_step(g), two.agent_step(g), f"step {k}")


def test_scalar_build_equals_the_lane_kernels(monkeypatch, c_backend):
    """The loop built without vector lanes (QUADGEN_HOST_NO_VECTOR: the scalar functions, one vehicle
    at a time) flies the lane kernels' flight: the lanes are bit-identical to the scalar functions."""
    flags, libs = cbuild.host_options()
    scalar_flags = (*flags, "-DQUADGEN_HOST_NO_VECTOR")
    src = backend_mod._generated("c/host/quadgen_flight.c")
    lib = cbuild.build_shared("quadgen_host_scalar", [src], [src.with_name("quadgen_host.c")], scalar_flags, libs)
    monkeypatch.setattr(backend_mod, "host_library", lambda openmp=False, exact=True: lib)
    scalar = CBackend(PARAMS)
    monkeypatch.undo()
    a, b = (make_flight(PARAMS, "outdoor", "paper", 5, be) for be in (scalar, c_backend))
    _same(a.reset(list(range(5))), b.reset(list(range(5))), "reset")
    g = np.tile(a.manual_gains, (5, 1))
    for k in range(60):
        _same(a.agent_step(g), b.agent_step(g), f"step {k}")


def test_segments_are_the_steps_of_the_process():
    """DisturbanceProcess.segment returns, row for row, what step_state returns step by step."""
    x = np.zeros((4, layout.N_STATE))
    x[:, 2], x[:, 3] = -2.0, np.array([0.0, 1.0, 3.0, 6.0])
    for name in ("outdoor", "nominal", "gps_walk"):
        a, b = (DisturbanceProcess(name, 4, 0.0025, [5, 6, 7, 8]) for _ in range(2))
        t, k = 0.0, 0
        for want in (1, 7, 50, 40, 3, 100):
            d, noise, lag = a.segment(t, x, want)
            assert 1 <= d.shape[0] <= want and noise.shape == (d.shape[0], 4, layout.N_STATE)
            for j in range(d.shape[0]):
                k += 1
                d1, n1, l1 = b.step_state(k * 0.0025, x)
                assert np.array_equal(d[j], d1) and np.array_equal(noise[j], n1) and np.array_equal(lag, l1)
            t = (k + 1) * 0.0025
    with pytest.raises(ScenarioError, match="max_steps"):
        a.segment(0.0, x, 0)


def test_loop_checks_its_inputs(c_backend):
    loop = CFlightLoop(c_backend, 2, 20)
    with pytest.raises(ValueError, match="C-contiguous"):
        loop.bind_state(np.zeros((2, 12)), np.zeros((3, 4)), np.zeros((2, layout.N_CTRL)))
    with pytest.raises(ValueError, match="reference table"):
        loop.bind_reference(np.zeros((10, 3)))
    loop.bind_state(np.zeros((2, 12)), np.zeros((2, 4)), np.zeros((2, layout.N_CTRL)))
    loop.bind_vehicles(np.zeros((2, layout.N_GAINS)), PARAMS.to_vector(), None)
    loop.bind_reference(np.zeros((21, layout.N_REF)))
    d, noise, lag = np.zeros((20, 2, layout.N_DIST)), np.zeros((20, 2, 12)), np.ones((2, 1))
    with pytest.raises(ValueError, match="outside the reference table"):
        loop.run(2, d, noise, lag, 0, loop.single, 0)
    with pytest.raises(ValueError, match="records"):
        loop.run(0, np.zeros((20, 2, layout.N_DIST)), np.zeros((20, 2, 12)), lag, 1, Records.empty(0, 2), 0)
    with pytest.raises(ValueError, match="not"):
        loop.run(0, np.zeros((20, 3, layout.N_DIST)), noise, lag, 0, loop.single, 0)


def test_prepared_call_equals_call(c_backend):
    """The prepared form of a registry function returns what Backend.call returns, input after input,
    and refuses a per-vehicle P of another batch size."""
    rng = np.random.default_rng(2)
    prepared = c_backend.prepared("controller_step", 5)
    for _ in range(3):
        args = (rng.normal(size=(5, layout.N_CTRL)), rng.normal(size=(5, layout.N_STATE)) * 0.1,
                rng.normal(size=(5, layout.N_REF)), np.tile(PARAMS.gains.to_vector(), (5, 1)))
        for u, v in zip(prepared(*args), c_backend.call("controller_step", *args), strict=True):
            assert np.array_equal(u, v)
    be = load_backend("c", PARAMS)
    be.P = np.tile(PARAMS.to_vector(), (3, 1))
    with pytest.raises(ValueError, match="rows"):
        be.prepared("controller_step", 5)
    with pytest.raises(KeyError):
        c_backend.prepared("no_such_function", 5)
