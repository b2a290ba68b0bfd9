"""The run-time guard of the deployed agent (quadgen/model/guard.py, docs/guard.md): its law, the
same law in the flight loop (quadgen.sim.engine.runner.fly) and in the generated C autopilot (SITL)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadgen.deploy import autopilot_export as apx
from quadgen.deploy.envelope import envelope_from_observations
from quadgen.deploy.export import checkpoint_actor
from quadgen.deploy.sitl import run_sitl
from quadgen.model import guard, layout, load_params
from quadgen.rl.shipped import DEFAULT_AGENT
from quadgen.sim.engine.backend import load_backend
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.reference.trajectories import CallableTrajectory, get_trajectory

TS = 0.05


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def backend(params):
    return load_backend("c", params)


def _step(backend, u, err, sat, state, n):
    m = np.atleast_2d
    return backend.call("agent_guard", m(u), m([[err]]), m([[sat]]), m(state), m(n))


def test_inside_the_envelope_the_action_passes_unchanged(backend):
    n = np.array([[0.3, -1.0, 0.5, 0.0, 1.0]])
    n_eff, state, engaged = _step(backend, np.full(12, 0.9), 0.01, 0.0, guard.GUARD_STATE_INIT, n)
    np.testing.assert_array_equal(n_eff, n)
    assert state[0, 2] == 1.0 and engaged[0, 0] == 0.0


def test_out_of_envelope_fades_out_then_back_in(backend):
    n = np.ones((1, 5))
    state = np.array([guard.GUARD_STATE_INIT])
    u_out = np.zeros(12)
    u_out[4] = 1.5   # theta beyond the training envelope
    weights = []
    for _ in range(20):   # 1 s outside
        n_eff, state, engaged = _step(backend, u_out, 0.01, 0.0, state, n)
        weights.append(state[0, 2])
        assert engaged[0, 0] == 1.0
    np.testing.assert_allclose(weights, np.exp(-TS / guard.FADE_OUT_TAU_S) ** np.arange(1, 21), rtol=1e-12)
    np.testing.assert_allclose(n_eff, weights[-1] * n)
    assert weights[-1] < 0.02 and np.all(np.diff(weights) < 0)   # smooth, monotone
    w = weights[-1]
    for _ in range(60):   # 3 s back inside: the agent returns with the fade-in time constant
        n_eff, state, engaged = _step(backend, np.zeros(12), 0.01, 0.0, state, n)
    expect = 1 - (1 - w) * math.exp(-60 * TS / guard.FADE_IN_TAU_S)
    assert state[0, 2] == pytest.approx(expect, rel=1e-9)


@pytest.mark.parametrize("signal", ["error", "saturation", "nan"])
def test_loop_health_trips(backend, signal):
    state = np.array([guard.GUARD_STATE_INIT])
    err, sat = {"error": (0.6, 0.0), "saturation": (0.01, 1.0), "nan": (math.nan, 0.0)}[signal]
    tripped_after = None
    for k in range(60):
        _, state, engaged = _step(backend, np.zeros(12), err, sat, state, np.ones((1, 5)))
        if engaged[0, 0] and tripped_after is None:
            tripped_after = k
    assert tripped_after is not None and state[0, 2] < 0.01
    if signal == "nan":
        assert tripped_after == 0
    else:   # the means need time to build up (1 s time constant): no trip on one bad step
        assert 5 <= tripped_after <= 40


def test_a_corrupted_state_restarts_with_the_manual_gains(backend):
    n_eff, state, _ = _step(backend, np.zeros(12), 0.0, 0.0, [math.nan, 0.0, 1.0], np.ones((1, 5)))
    assert np.all(np.isfinite(state)) and state[0, 2] < 0.1 and np.all(np.abs(n_eff) < 0.1)


def test_envelope_is_widened_and_rounded_outward():
    obs = np.zeros((10, 12))
    obs[:, 0] = np.linspace(-2.0, 2.0, 10)
    env = envelope_from_observations(obs)
    lo, hi = env["center"] - env["halfwidth"], env["center"] + env["halfwidth"]
    assert lo[0] <= -2.0 - 0.25 * 4 - 1.0 + 1e-9 and hi[0] >= 2.0 + 0.25 * 4 + 1.0 - 1e-9
    assert lo[3] == pytest.approx(-0.1) and hi[9] == pytest.approx(0.05)


JUMP_S = 5.0  # when the constructed bad case's reference jumps


def _jump(params):
    """The paper's task whose reference jumps 40 m east at JUMP_S: a position error five times the
    largest the agent met in training, outside its envelope whatever the observation kind (the
    tracking observation does not see where the task is, only how far the vehicle is from it)."""
    paper = get_trajectory("paper", params.trajectory)

    def fn(t):
        t = np.asarray(t, dtype=float)
        r = paper.reference(t)
        r[:, 1] += np.where(t >= JUMP_S, 40.0, 0.0)
        return r

    return CallableTrajectory(fn, paper.duration)


@pytest.fixture(scope="module")
def shipped():
    if not DEFAULT_AGENT.is_file():
        pytest.skip("no shipped default agent")
    actor = checkpoint_actor(None)
    return actor.arrays, actor.observation


def _policy(arrays, kind):
    """The shipped actor as the C autopilot flies it (compressed, quadgen.codegen.actor_quant); the
    flight computes the observation kind it was trained on."""
    from quadgen.codegen.actor_quant import policy

    return policy(arrays, observation=kind)


def test_flight_falls_back_to_the_manual_gains_off_the_envelope(params, shipped):
    arrays, kind = shipped
    flight = make_flight(params, "nominal", _jump(params), 1, "c")
    log = fly(flight, [0], policy=_policy(arrays, kind), guard=arrays)
    w = log.meta["guard_weight"][:, 0]
    k = int(round(JUMP_S / params.agent.period_s))
    assert np.all(w[:k - 1] == 1.0)                   # on the task: the agent fully in
    assert w[k] < 1.0 and w[k + 25] < 0.01             # out from the jump's step; faded within 1.3 s
    manual = params.gains.tuned()
    assert np.all(w[k + 25:k + 40] < 0.01)
    # k = k0 (1 + a w n) with |n| <= 1: within a * 0.01 of the manual gains while w < 0.01.
    a = params.agent.gain_law_a
    np.testing.assert_allclose(log.gains[k + 25:k + 40, 0], np.broadcast_to(manual, (15, 5)), rtol=a * 0.01)
    assert w[-1] > 0.99                                # back on the task: faded back in
    # On the task it was trained on the guard never engages: the agent flies as without it.
    home = make_flight(params, "nominal", "paper", 1, "c")
    guarded = fly(home, [0], policy=_policy(arrays, kind), guard=arrays)
    plain = fly(home, [0], policy=_policy(arrays, kind))
    np.testing.assert_array_equal(guarded.gains, plain.gains)
    assert np.all(guarded.meta["guard_weight"] == 1.0)


def test_c_autopilot_guards_the_same_way(params, shipped):
    """SITL (the generated C autopilot in the loop) engages the guard off the envelope, sets its status
    bit, and its flight agrees with the Python flight loop's guarded flight."""
    arrays, kind = shipped
    traj = _jump(params)
    sitl = run_sitl(arrays, params, trajectory=traj, observation=kind)
    assert sitl.status_counts.get("guard", 0) > 0.5 / params.controller.dt  # engaged for over half a second
    flight = make_flight(params, "nominal", traj, 1, "c")
    log = fly(flight, [0], policy=_policy(arrays, kind), guard=arrays)
    rmse_py = float(np.sqrt(np.mean(log.agent_err[:, 0] ** 2)))
    assert sitl.rmse == pytest.approx(rmse_py, rel=1e-4)
    np.testing.assert_allclose(sitl.gains, log.gains[:, 0], rtol=1e-4)
    assert apx.STATUS_GUARD == 1 << 16 and layout.N_GUARD == 3
