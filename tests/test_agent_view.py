"""The agent step's gain law and end-of-step view in generated C (quadgen/sim/engine/agent_view.py,
``quadgen_flight_observe`` of generated/c/host/quadgen_flight.c) equal, bit for bit, what the loop in
Python computes from the same numbers through the registry's calls: on adversarial inputs (NaN,
infinities, values past the envelope, overflowing norms), for tails of the lanes and of the 64-vehicle
chunks, in the exact and the vector-libm builds; over whole flights and the environments, every output
of every step; and the arrays a step returns are its own (no later step writes into them)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadgen.model import layout, load_params
from quadgen.sim.conditions.disturbance_process import DisturbanceProcess
from quadgen.sim.engine.agent_view import STEP_FIELDS, AgentView, Blocks
from quadgen.sim.engine.backend import CBackend, load_backend
from quadgen.sim.engine.flight import AgentStepResult
from quadgen.sim.learning.env import GainTuningVecEnv, make_flight
from quadgen.sim.reference.trajectories import CircuitTrajectory

PARAMS = load_params()
RESULT_FIELDS = tuple(f.name for f in dataclasses.fields(AgentStepResult))
_E = slice(layout.AUX.index("e_phi"), layout.AUX.index("e_psi") + 1)


@pytest.fixture(scope="module", params=[True, False], ids=["exact", "vector-libm"])
def backend(request) -> CBackend:
    return load_backend("c", PARAMS, exact=request.param)


def _adversarial(rng: np.random.Generator, shape: tuple[int, ...], scale: float) -> np.ndarray:
    """Normal values with NaN, infinities, values far past any envelope bound and ones whose square overflows."""
    a = rng.normal(size=shape) * scale
    pick = rng.uniform(size=shape)
    a[pick < 0.02] = np.nan
    a[(pick >= 0.02) & (pick < 0.03)] = np.inf
    a[(pick >= 0.03) & (pick < 0.04)] = -np.inf
    a[(pick >= 0.04) & (pick < 0.06)] = 1e200
    a[(pick >= 0.06) & (pick < 0.08)] *= 1e4
    return a


def _reference(be, kind, first, x, noise_meas, noise_last, ref, aux):
    """The view row by row as BatchedFlight._result computes it, through the backend's calls."""
    rows, n = x.shape[:2]
    out = {k: [] for k in ("obs", "e_eta", "err_norm", "reward", "obs_f32", "diverged", "ref")}
    with np.errstate(all="ignore"):  # the adversarial values overflow and make NaN, on purpose
        for r in range(rows):
            _reference_row(be, kind, first, x[r], noise_meas[r], noise_last[r], ref[r], aux[r], out)
    return {k: np.array(v) for k, v in out.items()}


def _reference_row(be, kind, first, x, noise_meas, noise_last, ref, aux, out) -> None:
    """One row (agent step) of :func:`_reference`, appended to ``out``."""
    n = x.shape[0]
    ref_r = np.broadcast_to(ref, (n, layout.N_REF))
    obs = be.call(f"observation_{kind}", x + noise_meas, ref_r, aux[:, _E], np.full((n, 1), first))[0]
    i_e = layout.OBSERVATIONS[kind].index("e_phi")
    e_meas = obs[:, i_e:i_e + 3]
    e_true = e_meas + noise_last[:, 6:9]
    e_true[:, 2] = be.call("wrap_angle", e_true[:, 2:3])[0][:, 0]
    err = np.linalg.norm(e_true, axis=1)
    out["obs"].append(obs)
    out["e_eta"].append(e_meas)
    out["err_norm"].append(err)
    out["reward"].append(be.reward(err[:, None]).ravel())
    out["obs_f32"].append(np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32))
    out["diverged"].append(~np.isfinite(err) | ~np.all(np.isfinite(x), axis=1))
    out["ref"].append(np.array(ref_r))


@pytest.mark.parametrize("n", [1, 3, 5, 16, 64, 70, 131])
def test_view_equals_the_registry_calls(n, backend):
    rng = np.random.default_rng(n)
    view = AgentView(backend, n)
    rows = 3
    diverged = []
    for kind in layout.OBSERVATIONS:
        for first in (0.0, 1.0):
            for shared in (True, False):
                x = _adversarial(rng, (rows, n, layout.N_STATE), 2.0)
                noise_meas = _adversarial(rng, (rows, n, layout.N_STATE), 0.01)
                noise_last = _adversarial(rng, (rows, n, layout.N_STATE), 0.01)
                aux = _adversarial(rng, (rows, n, layout.N_AUX), 1.5)
                ref = _adversarial(rng, (rows, layout.N_REF) if shared else (rows, n, layout.N_REF), 3.0)
                ref_full = ref[:, None, :] if shared else ref
                want = _reference(backend, kind, first, x, noise_meas, noise_last, ref_full, aux)
                got = view.observe(view.kind(kind), first, x, noise_meas, noise_last, ref, aux)
                one = view.observe(view.kind(kind), first, x[1], noise_meas[1], noise_last[1], ref[1], aux[1])
                for name, w in want.items():
                    assert got[name].dtype == w.dtype and got[name].shape == w.shape, name
                    assert np.array_equal(got[name], w, equal_nan=True), f"{kind} first={first} {name}"
                    assert np.array_equal(one[name], w[1], equal_nan=True), f"{kind} one row {name}"
                diverged.append(want["diverged"].ravel())
    # the adversarial draws give both outcomes (over every kind: a single small draw may give one only)
    assert np.concatenate(diverged).any() and not np.concatenate(diverged).all()


@pytest.mark.parametrize("n", [1, 5, 16])
def test_gain_law_equals_the_registry_call(n, backend):
    rng = np.random.default_rng(10 + n)
    view = AgentView(backend, n)
    manual, a = PARAMS.gains.to_vector(), np.full((n, 1), PARAMS.agent.gain_law_a)
    differs = 0
    for _ in range(20):
        action = _adversarial(rng, (n, layout.N_TUNED), 1.0)
        action[rng.uniform(size=action.shape) < 0.05] = 1e31  # finite but past the law's 1e30
        want = backend.call("gains_from_action", np.tile(manual, (n, 1)), action, a)[0]
        got = view.gains(manual, action, a)
        assert np.array_equal(got, want)
        clipped = backend.call("gains_from_action", np.tile(manual, (n, 1)), np.clip(action, -1.0, 1.0), a)[0]
        assert np.array_equal(view.gains(manual, action, a, clip=True), clipped)  # numpy.clip's, NaN kept
        differs += not np.array_equal(clipped, want)  # infinities and |n| >= 1e30: manual unclipped, else 1
    assert differs > 0
    with pytest.raises(ValueError, match="manual gains"):
        view.gains(manual[:5], action, a)


def test_step_outputs_are_the_result_fields_in_order():
    assert STEP_FIELDS == RESULT_FIELDS  # the flight builds AgentStepResult(*outputs)


def test_blocks_hand_out_every_row_once():
    blocks = Blocks([((3, 2), np.float64), ((3,), np.bool_)])
    taken = []
    for i in range(3 * blocks._rows + 1):
        (a, b), _ = blocks.take()
        a[...] = i
        b[...] = i % 2
        taken.append((a, b))
    for i, (a, b) in enumerate(taken):
        assert np.all(a == i) and np.all(b == bool(i % 2))


def _pair(scenario, n, **kw):
    c, py = (make_flight(PARAMS, scenario, "paper", n, "c", **kw) for _ in range(2))
    py.loop = "python"
    return c, py


def _same_result(a: AgentStepResult, b: AgentStepResult, where: str) -> None:
    for name in RESULT_FIELDS:
        u, v = getattr(a, name), getattr(b, name)
        assert u.dtype == v.dtype and u.shape == v.shape, (where, name)
        assert np.array_equal(u, v, equal_nan=True), f"{where}: {name}"


@pytest.mark.parametrize(("scenario", "n", "observation"), [("outdoor", 5, "tracking"), ("nominal", 3, "paper"),
                                                            ("gps_walk", 6, "tracking")])
def test_every_output_of_the_c_step_equals_the_python_loop(scenario, n, observation):
    """Changing gains every step; results kept and compared at the end (no step writes into an earlier
    step's arrays); a vehicle whose state turns NaN is flagged the same way."""
    c, py = _pair(scenario, n, observation=observation)
    seeds = list(range(40, 40 + n))
    _same_result(c.reset(seeds), py.reset(seeds), "reset")
    rng = np.random.default_rng(n)
    kept = []
    for k in range(160):
        action = rng.uniform(-1.2, 1.2, (n, layout.N_TUNED))
        g_c, g_py = c.gains_for_action(action), py.gains_for_action(action)
        assert np.array_equal(g_c, g_py)
        if k == 150:
            c.x[n - 1, 4] = py.x[n - 1, 4] = np.nan
        a, b = c.agent_step(g_c), py.agent_step(g_py)
        _same_result(a, b, f"step {k}")
        kept.append((a, {name: np.copy(getattr(a, name)) for name in RESULT_FIELDS}))
    assert kept[-1][0].diverged[n - 1] and not kept[-1][0].diverged[0]
    for k, (res, copy) in enumerate(kept):
        for name in RESULT_FIELDS:
            assert np.array_equal(getattr(res, name), copy[name], equal_nan=True), f"step {k} {name} overwritten"


def test_split_blocks_mismatched_plants_and_held_gains():
    """Disturbance blocks that end inside agent steps, one plant and reference per vehicle, and agent_steps
    (many agent steps per call, one view call for all): every output equals the Python loop's."""
    n = 6
    c, py = _pair("outdoor", n)
    rng = np.random.default_rng(5)
    P = np.tile(PARAMS.to_vector(), (n, 1)) * rng.uniform(0.8, 1.2, (n, layout.N_PARAMS))
    table = np.repeat(c.ref_table[:, None, :], n, axis=1) + rng.uniform(-1, 1, (1, n, layout.N_REF)) * 0.2
    for f in (c, py):
        f.disturbance = DisturbanceProcess(f.scenario, n, f.dt, list(range(n)), block_steps=30)
        f.set_plant(P)
        f.set_reference_table(table)
    _same_result(c.reset(list(range(n))), py.reset(list(range(n))), "reset")
    for k in range(50):
        g = c.gains_for_action(rng.uniform(-1, 1, (n, layout.N_TUNED)))
        _same_result(c.agent_step(g), py.agent_step(g), f"step {k}")
    g = c.gains_for_action(rng.uniform(-1, 1, (n, layout.N_TUNED)))
    for k, (a, b) in enumerate(zip(c.agent_steps(g, 37), [py.agent_step(g) for _ in range(37)], strict=True)):
        _same_result(a, b, f"held step {k}")


def _short_trajectory():
    """A 6 s circuit: episodes of 120 agent steps, so the test sees episode ends and autoresets."""
    return CircuitTrajectory(takeoff_s=1.5, hover1_s=0.5, circle_s=2.0, hover2_s=0.5, landing_s=1.5,
                             altitude_m=1.0, radius_m=1.0)


@pytest.mark.parametrize("reward", ["eq26", "squared_error", "paired_squared_error"])
def test_vector_env_equals_the_python_loop(reward):
    """Two episodes and their autoresets, the C loop against the Python loop: observations, rewards,
    terminated, truncated and every info entry identical; the returned arrays stay as returned."""
    n = 5
    kw = {"reward": reward, "observation": "tracking",
          "randomize": {"scenario": "outdoor", "part_probability": 0.5, "magnitude": [0.5, 1.5]}}
    envs = [GainTuningVecEnv(n, "nominal", PARAMS, "c", trajectory=_short_trajectory(), seed=2, **kw)
            for _ in range(2)]
    for f in (envs[1].flight, envs[1].reference):
        if f is not None:
            f.loop = "python"
    first = [e.reset(seed=2)[0] for e in envs]
    assert np.array_equal(*first)
    rng = np.random.default_rng(3)
    kept, ends = [], 0
    for k in range(250):
        action = rng.uniform(-1, 1, (n, layout.N_TUNED)).astype(np.float32)
        c_out, py_out = (e.step(action) for e in envs)
        for i, (u, v) in enumerate(zip(c_out[:4], py_out[:4], strict=True)):
            assert u.dtype == v.dtype and np.array_equal(u, v), f"step {k} output {i}"
        assert set(c_out[4]) == set(py_out[4])
        for key in c_out[4]:
            assert np.array_equal(c_out[4][key], py_out[4][key]), f"step {k} info {key}"
        ends += bool(c_out[3].any())
        kept.append((c_out, [np.copy(a) for a in c_out[:4]]))
    assert ends == 2
    for k, (out, copy) in enumerate(kept):
        assert all(np.array_equal(a, b) for a, b in zip(out[:4], copy, strict=True)), f"step {k} overwritten"
