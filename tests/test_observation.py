"""The agent's observation, written once in the registry (quadgen/model/observation.py).

- ``paper`` is the paper's S = [p, eta, r_p - p, e_eta] (section 4.1), as the simulator computed it by
  hand before the registry had it;
- ``tracking`` has no absolute position or heading: a flight shifted anywhere, or turned about the
  vertical to any heading, gives the same observation;
- ``history`` is ``tracking`` with the body rates replaced by a memory, the attitude error's
  exponential average over the agent steps, the same in the registry, the simulator and the C autopilot;
- invalid measurements clear the validity flag; a NaN reference is "not controlled" (zero error);
- the C backends compute the same function (host double, and the float target through the
  autopilot), and the simulator flies the generated one.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.model import layout
from quadgen.sim.engine.backend import load_backend

KINDS = tuple(layout.OBSERVATIONS)


@pytest.fixture(scope="module")
def numpy_backend(params):
    return load_backend("numpy", params)


@pytest.fixture(scope="module")
def c_backend(params):
    return load_backend("c", params)


def _cases(n: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, layout.N_STATE))
    x[:, 0:3] *= 20.0
    x[:, 8] = rng.uniform(-np.pi, np.pi, n)
    ref = layout.full_reference(np.column_stack([rng.normal(size=(n, 3)) * 20.0, rng.uniform(-4, 4, n)]))
    e_eta = rng.normal(size=(n, 3)) * 0.3
    return x, ref, e_eta


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def test_paper_kind_is_the_papers_state(numpy_backend):
    x, ref, e_eta = _cases()
    n = len(x)
    obs, valid = numpy_backend.call("observation_paper", x, ref, e_eta, np.zeros((n, 1)))
    expected = np.concatenate([x[:, 0:3], x[:, 6:9], ref[:, 0:3] - x[:, 0:3], e_eta], axis=1)
    np.testing.assert_allclose(obs, expected, rtol=0, atol=1e-12)
    assert np.all(valid == 1.0)
    # Before the controller's first step: e_eta = [0, 0, wrap(psi_r - psi)].
    obs0, _ = numpy_backend.call("observation_paper", x, ref, e_eta, np.ones((n, 1)))
    np.testing.assert_allclose(obs0[:, 9:11], 0.0)
    np.testing.assert_allclose(obs0[:, 11], _wrap(ref[:, 3] - x[:, 8]), atol=1e-12)


def test_tracking_kind_is_invariant_to_position_and_heading(numpy_backend):
    x, ref, e_eta = _cases(seed=1)
    n = len(x)
    first = np.zeros((n, 1))
    obs, _ = numpy_backend.call("observation_tracking", x, ref, e_eta, first)
    # Shift the vehicle and its reference together: same observation.
    shift = np.array([123.0, -45.0, -7.0])
    xs, rs = x.copy(), ref.copy()
    xs[:, 0:3] += shift
    rs[:, 0:3] += shift
    np.testing.assert_allclose(numpy_backend.call("observation_tracking", xs, rs, e_eta, first)[0], obs, atol=1e-9)
    # Turn the whole scene about the vertical (NED z) by beta: positions, velocities, yaw, yaw reference.
    beta = 1.234
    c, s = np.cos(beta), np.sin(beta)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    xr, rr = x.copy(), ref.copy()
    xr[:, 0:3] = x[:, 0:3] @ rot.T
    xr[:, 3:6] = x[:, 3:6] @ rot.T
    xr[:, 8] = x[:, 8] + beta
    rr[:, 0:3] = ref[:, 0:3] @ rot.T
    rr[:, 3] = ref[:, 3] + beta
    np.testing.assert_allclose(numpy_backend.call("observation_tracking", xr, rr, e_eta, first)[0], obs, atol=1e-9)
    # And the paper's kind is not invariant (it holds p and psi).
    paper, _ = numpy_backend.call("observation_paper", xr, rr, e_eta, first)
    assert not np.allclose(paper, numpy_backend.call("observation_paper", x, ref, e_eta, first)[0])


def test_tracking_kind_elements(numpy_backend):
    """Heading frame: a vehicle at yaw 90 deg (facing east) with the reference 1 m east of it has the
    error straight ahead; flying north it moves to its left (FRD: negative right)."""
    x = np.zeros((1, layout.N_STATE))
    x[0, 8] = np.pi / 2
    x[0, 3] = 2.0                    # 2 m/s north
    x[0, 9:12] = [0.1, -0.2, 0.3]
    ref = layout.full_reference(np.array([[0.0, 1.0, -0.5, np.pi / 2]]))
    obs, valid = numpy_backend.call("observation_tracking", x, ref, np.array([[0.01, 0.02, 0.03]]), np.zeros((1, 1)))
    names = layout.OBSERVATIONS["tracking"]
    got = dict(zip(names, obs[0], strict=True))
    assert got["e_fwd"] == pytest.approx(1.0) and got["e_right"] == pytest.approx(0.0, abs=1e-12)
    assert got["e_down"] == pytest.approx(-0.5)
    assert got["v_fwd"] == pytest.approx(0.0, abs=1e-12) and got["v_right"] == pytest.approx(-2.0)
    assert (got["p"], got["q"], got["r"]) == pytest.approx((0.1, -0.2, 0.3))
    assert (got["e_phi"], got["e_theta"], got["e_psi"]) == pytest.approx((0.01, 0.02, 0.03))
    assert valid[0, 0] == 1.0


@pytest.mark.parametrize("kind", KINDS)
def test_validity(numpy_backend, kind):
    x, ref, e_eta = _cases(n=4, seed=2)
    first = np.zeros((4, 1))
    fn = f"observation_{kind}"
    x[0, 4] = np.nan                 # a measured velocity
    x[1, 10] = 1e3                   # a body rate beyond the gyro's range
    ref[2, 0] = np.nan               # "not controlled": valid, zero error on that axis
    ref[3, 1] = np.inf               # a reference beyond its bound: bad
    obs, valid = numpy_backend.call(fn, x, ref, e_eta, first)
    assert valid[:, 0].tolist() == [0.0, 0.0, 1.0, 0.0]
    assert np.all(np.isfinite(obs))  # invalid values read 0; the flag carries them
    e_index = layout.OBSERVATIONS[kind].index("e_x" if kind == "paper" else "e_fwd")
    if kind == "paper":
        assert obs[2, e_index] == 0.0
    # A NaN yaw reference holds the heading: valid, and before the first step e_psi = 0.
    x2, ref2, e2 = _cases(n=1, seed=3)
    ref2[0, 3] = np.nan
    obs2, valid2 = numpy_backend.call(fn, x2, ref2, e2, np.ones((1, 1)))
    assert valid2[0, 0] == 1.0 and obs2[0, layout.OBSERVATIONS[kind].index("e_psi")] == 0.0


@pytest.mark.parametrize("kind", KINDS)
def test_host_c_matches_numpy(numpy_backend, c_backend, kind):
    x, ref, e_eta = _cases(n=32, seed=4)
    for first in (0.0, 1.0):
        f = np.full((32, 1), first)
        a = numpy_backend.call(f"observation_{kind}", x, ref, e_eta, f)
        b = c_backend.call(f"observation_{kind}", x, ref, e_eta, f)
        np.testing.assert_allclose(b[0], a[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(b[1], a[1])


def test_flight_uses_the_generated_observation(params, c_backend):
    """BatchedFlight's observation is the registry's for its kind, at every agent step."""
    from quadgen.sim.conditions.scenarios import get_scenario
    from quadgen.sim.engine.flight import BatchedFlight
    from quadgen.sim.reference.trajectories import get_trajectory

    for kind in KINDS:
        flight = BatchedFlight(params, get_trajectory("circle_heading", params.trajectory), get_scenario("nominal"),
                               2, c_backend, observation=kind)
        res = flight.reset([0, 1])
        for _ in range(30):
            res = flight.agent_step(np.tile(flight.manual_gains, (2, 1)))
        obs, _ = c_backend.call(f"observation_{kind}", res.x, res.ref, res.e_eta, np.zeros((2, 1)))
        k = layout.N_OBS - (layout.N_MEMORY if kind in layout.MEMORY_KINDS else 0)   # the memory: below
        np.testing.assert_allclose(res.obs[:, :k], obs[:, :k], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="unknown observation"):
        BatchedFlight(params, get_trajectory("paper", params.trajectory), get_scenario("nominal"), 1, c_backend,
                      observation="absolute")


def test_history_kind_is_tracking_with_the_memory_input(numpy_backend):
    """observation_history: tracking's first nine elements, and e_eta (the memory's input) in m's place."""
    x, ref, e_eta = _cases(n=16, seed=7)
    for first in (0.0, 1.0):
        f = np.full((16, 1), first)
        hist, hv = numpy_backend.call("observation_history", x, ref, e_eta, f)
        track, tv = numpy_backend.call("observation_tracking", x, ref, e_eta, f)
        np.testing.assert_array_equal(hist[:, :9], track[:, :9])
        np.testing.assert_array_equal(hist[:, 9:], hist[:, 3:6])
        np.testing.assert_array_equal(hv, tv)


@pytest.mark.parametrize("backend_name", ["numpy", "c"])
def test_observation_memory_is_an_exponential_average(params, backend_name):
    """m = e on the first step, then m + w (e - m) with w = 1 - exp(-Ts / tau); held on an invalid
    observation; the first nine elements pass; numpy and host C alike."""
    from quadgen.model.observation import MEMORY_TAU_S, memory_weight

    be = load_backend(backend_name, params)
    w = memory_weight(params.agent.period_s)
    assert w == pytest.approx(1.0 - np.exp(-params.agent.period_s / MEMORY_TAU_S))
    rng = np.random.default_rng(3)
    obs = rng.normal(size=(5, layout.N_OBS))
    memory = rng.normal(size=(5, layout.N_MEMORY))
    one, zero = np.ones((5, 1)), np.zeros((5, 1))
    out, m = be.call("observation_memory", memory, obs, one, one)          # first: the input
    np.testing.assert_array_equal(m, obs[:, 9:])
    out, m = be.call("observation_memory", memory, obs, one, zero)
    np.testing.assert_allclose(m, memory + w * (obs[:, 9:] - memory), rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(out[:, :9], obs[:, :9])
    np.testing.assert_array_equal(out[:, 9:], m)
    _, held = be.call("observation_memory", memory, obs, zero, zero)       # invalid: held
    np.testing.assert_array_equal(held, memory)
    bad = obs.copy()
    bad[:, 9:] = np.nan
    _, held = be.call("observation_memory", memory, bad, zero, zero)       # and a NaN input never leaks
    np.testing.assert_array_equal(held, memory)


@pytest.mark.parametrize("loop", ["c", "python"])
def test_flight_carries_the_memory(params, c_backend, loop):
    """BatchedFlight with the history kind: m is the average of the e_eta it observed, from its first
    observation on, in the C loop, the Python loop and the batched agent steps alike."""
    from quadgen.model.observation import memory_weight
    from quadgen.sim.conditions.scenarios import get_scenario
    from quadgen.sim.engine.flight import BatchedFlight
    from quadgen.sim.reference.trajectories import get_trajectory

    w = memory_weight(params.agent.period_s)
    flight = BatchedFlight(params, get_trajectory("paper", params.trajectory), get_scenario("wind"), 3, c_backend,
                           observation="history")
    if loop == "python":
        flight.loop = "python"
    res = flight.reset([4, 5, 6])
    m = res.obs[:, 3:6].copy()
    np.testing.assert_array_equal(res.obs[:, 9:], m)
    gains = np.tile(flight.manual_gains, (3, 1))
    for _ in range(40):
        res = flight.agent_step(gains)
        m = m + w * (res.obs[:, 3:6] - m)
        np.testing.assert_allclose(res.obs[:, 9:], m, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(res.obs_f32, res.obs.astype(np.float32))
    assert np.abs(m).max() > 1e-4
    batched = flight.agent_steps(gains, 5)
    for r in batched:
        m = m + w * (r.obs[:, 3:6] - m)
        np.testing.assert_allclose(r.obs[:, 9:], m, rtol=1e-12, atol=1e-15)


def test_autopilot_carries_the_memory_in_float(params):
    """The C autopilot built for a history actor steps its memory once per observation it takes (the
    agent step's, then this call's), from the first observation's e_eta on."""
    from quadgen.codegen import actor_arrays as ax
    from quadgen.deploy import autopilot_export as apx
    from quadgen.model.observation import memory_weight

    w = memory_weight(params.agent.period_s)
    ap = apx.HostAutopilot.build(ax.random_actor_arrays(0), params, observation="history")
    ap.reset()
    meas = np.zeros(layout.N_STATE)
    meas[2], meas[6], meas[8] = -2.0, 0.05, 0.3
    ref = layout.full_reference(np.array([1.0, -0.5, -2.5, 0.1]))
    obs0 = ap.observation(meas, ref)
    np.testing.assert_array_equal(obs0[9:], obs0[3:6])                      # first: the input
    assert np.abs(obs0[3:6]).max() > 0
    ap.reset()
    for _ in range(ap.steps_per_agent + 1):       # two agent steps: the first (first = 1), then one after
        ap.step(meas, ref)
    obs = ap.observation(meas, ref)               # a third observation, on the same e_eta as the second
    e0, e1 = obs0[3:6], obs[3:6]
    expect = e0 + (1.0 - (1.0 - w) ** 2) * (e1 - e0)
    np.testing.assert_allclose(obs[9:], expect, rtol=1e-5, atol=1e-6)
    assert np.abs(e1 - e0).max() > 1e-3
