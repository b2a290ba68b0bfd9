"""One model, three executions: generated NumPy and host C (double) agree with CasADi to 1e-12 over
the flight envelope; the float target C agrees with the double within its first-order rounding bound;
non-finite inputs never reach the motors."""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.codegen.errorbound import U_FLOAT, float_error_bound
from quadgen.codegen.render import collect
from quadgen.codegen.target_host import TargetController
from quadgen.model import FUNCTION_NAMES, layout, load_params
from quadgen.sim.engine.backend import Backend, load_backend

N = 10_000
DEG = np.pi / 180
PARAMS = load_params()
TMAX = PARAMS.vehicle.Tmax
AUX = {name: i for i, name in enumerate(layout.AUX)}


def envelope_state(rng: np.random.Generator, n: int) -> np.ndarray:
    """States across the flight envelope: |phi|, |theta| < 80 deg, any psi, |v| < 10 m/s, |omega| < 5 rad/s."""
    return np.column_stack([
        rng.uniform(-10, 10, (n, 2)), rng.uniform(-10, 0, (n, 1)), rng.uniform(-10, 10, (n, 3)),
        rng.uniform(-80 * DEG, 80 * DEG, (n, 2)), rng.uniform(-np.pi, np.pi, (n, 1)), rng.uniform(-5, 5, (n, 3)),
    ])


def _with_feedforward(rng: np.random.Generator, pose: np.ndarray, nan_share: float = 0.1) -> np.ndarray:
    """A full reference: pose plus velocity and acceleration feed-forward, each element NaN ("not
    controlled", PX4 trajectory_setpoint) with probability ``nan_share``, position elements too."""
    n = pose.shape[0]
    ref = np.column_stack([pose, rng.uniform(-3, 3, (n, 3)), rng.uniform(-5, 5, (n, 3))])
    drop = rng.random(ref.shape) < nan_share
    drop[:, 3] &= rng.random(n) < 0.5  # fewer NaN yaws
    ref[drop] = np.nan
    return ref


def _with_integral(gains: np.ndarray) -> np.ndarray:
    """Gains with the velocity loop's integral action on (the paper's k_I = 0 would leave the
    integrators' code unexercised)."""
    g = np.array(gains, dtype=float)
    g[layout.GAINS.index("kI_z")], g[layout.GAINS.index("kI_xy")] = 1.5, 0.8
    return g


def port_sample(name: str, size: int, rng: np.random.Generator, n: int, x: np.ndarray) -> np.ndarray:
    """Random values of registry input ``name`` (x: the envelope states the references are relative to)."""
    manual = _with_integral(PARAMS.gains.to_vector())
    samplers = {
        "x": lambda: x, "x_meas": lambda: x,
        "T": lambda: rng.uniform(0, TMAX, (n, 4)), "motors": lambda: rng.uniform(0, TMAX, (n, 4)),
        "d": lambda: np.column_stack([
            rng.uniform(-5, 5, (n, 3)), rng.uniform(0, 0.5, (n, 2)), rng.uniform(0, 1e-4, (n, 1)),
            rng.uniform(-2, 2, (n, 3)), rng.uniform(0, 0.3, (n, 4)),       # wind, drag, gyro, force, motor loss
        ]),
        "ctrl_state": lambda: rng.uniform(-2, 2, (n, layout.N_CTRL)),
        "i_vel": lambda: rng.uniform(-2, 2, (n, 3)),
        "ref": lambda: _with_feedforward(
            rng, np.column_stack([x[:, :3] + rng.uniform(-5, 5, (n, 3)), rng.uniform(-np.pi, np.pi, (n, 1))])),
        "gains": lambda: manual * rng.uniform(0.6, 1.4, (n, layout.N_GAINS)),
        "noise": lambda: rng.normal(0, 0.02, (n, 12)),
        "lag": lambda: rng.uniform(1e-3, 1.0, (n, 1)), "T_cmd": lambda: rng.uniform(0, TMAX, (n, 4)),
        "motor_tau_s": lambda: 10 ** rng.uniform(-3, 0, (n, 1)), "dt": lambda: rng.uniform(1e-4, 0.02, (n, 1)),
        "eta": lambda: x[:, 6:9], "eta_r": lambda: x[:, 6:9] + rng.uniform(-0.3, 0.3, (n, 3)),
        "eta_dot": lambda: rng.uniform(-5, 5, (n, 3)), "omega": lambda: x[:, 9:12],
        "v": lambda: rng.uniform(-50, 50, (n, 3)),
        "k0": lambda: manual[list(layout.TUNED_INDEX)] * np.ones((n, 1)),
        "n": lambda: rng.uniform(-1.5, 1.5, (n, 5)), "a": lambda: rng.uniform(0, 0.9, (n, 1)),
        "err_norm": lambda: 10 ** rng.uniform(-6, 0, (n, 1)),
        "zf_xy": lambda: rng.uniform(-2, 2, (n, 2)), "zf_att": lambda: rng.uniform(-2, 2, (n, 2)),
        "T_total": lambda: rng.uniform(0, 4 * TMAX, (n, 1)), "M": lambda: rng.uniform(-1, 1, (n, 3)),
        "obs_u": lambda: rng.uniform(-1.3, 1.3, (n, 12)), "sat": lambda: rng.uniform(0, 1, (n, 1)),
        "guard_state": lambda: np.column_stack([rng.uniform(0, 0.3, (n, 1)), rng.uniform(0, 1, (n, 2))]),
        "angle": lambda: rng.uniform(-20, 20, (n, 1)),
        "e_eta": lambda: rng.uniform(-0.5, 0.5, (n, 3)), "first": lambda: (rng.uniform(0, 1, (n, 1)) < 0.2) * 1.0,
        "manual": lambda: manual * rng.uniform(0.6, 1.4, (n, layout.N_GAINS)),
        "memory": lambda: rng.uniform(-0.5, 0.5, (n, layout.N_MEMORY)), "obs": lambda: rng.normal(0, 1, (n, 12)),
        "valid": lambda: (rng.uniform(0, 1, (n, 1)) < 0.8) * 1.0,
    }
    out = samplers[name]()
    assert out.shape == (n, size), name
    return out


@pytest.fixture(scope="module")
def backends() -> dict[str, Backend]:
    return {name: load_backend(name, PARAMS) for name in ("casadi", "numpy", "c")}


def _assert_close(got: np.ndarray, ref: np.ndarray, what: str) -> None:
    """|got - ref| <= 1e-12 max(|ref|, 1): relative, absolute near zero."""
    err = np.abs(got - ref) / np.maximum(np.abs(ref), 1.0)
    assert np.all(np.isfinite(got) == np.isfinite(ref)), what
    worst = float(np.nanmax(err))
    assert worst <= 1e-12, f"{what}: max error {worst:.3g}"


@pytest.mark.parametrize("fn", FUNCTION_NAMES)
def test_generated_double_equals_casadi(fn: str, backends: dict[str, Backend]) -> None:
    rng = np.random.default_rng(FUNCTION_NAMES.index(fn))
    x = envelope_state(rng, N)
    ins, outs = backends["casadi"].signatures[fn]
    args = [port_sample(name, k, rng, N, x) for name, k in ins if name != "P"]
    ref = backends["casadi"].call(fn, *args)
    for name in ("numpy", "c"):
        got = backends[name].call(fn, *args)
        for (oname, _), g, r in zip(outs, got, ref, strict=True):
            assert g.shape == r.shape
            _assert_close(g, r, f"{name} {fn}.{oname}")


def test_closed_loop_step_exercises_both_regimes(backends: dict[str, Backend]) -> None:
    """The envelope sample is not trivially saturated or trivially nominal."""
    rng = np.random.default_rng(FUNCTION_NAMES.index("closed_loop_step"))
    x = envelope_state(rng, N)
    ins, _ = backends["casadi"].signatures["closed_loop_step"]
    args = [port_sample(name, k, rng, N, x) for name, k in ins if name != "P"]
    aux = backends["c"].closed_loop_step(*args)[4]
    on_ground = (backends["c"].closed_loop_step(*args)[0][:, 2] >= 0).mean()
    assert 0.5 < aux[:, AUX["saturated"]].mean() <= 1.0 and 0 < on_ground < 0.1


# --- float target C vs double ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def target() -> TargetController:
    return TargetController(PARAMS)


def near_hover(rng: np.random.Generator, n: int, c: Backend) -> list[np.ndarray]:
    """Flight-like states with small errors and the derivative filters settled (mostly unsaturated)."""
    x = np.column_stack([
        rng.uniform(-10, 10, (n, 2)), rng.uniform(-10, -1, (n, 1)), rng.uniform(-0.3, 0.3, (n, 3)),
        rng.uniform(-10 * DEG, 10 * DEG, (n, 2)), rng.uniform(-np.pi, np.pi, (n, 1)), rng.uniform(-0.5, 0.5, (n, 3)),
    ])
    ref = layout.full_reference(
        np.column_stack([x[:, :3] + rng.uniform(-0.05, 0.05, (n, 3)), x[:, 8:9] + rng.uniform(-0.1, 0.1, (n, 1))]))
    gains = _with_integral(PARAMS.gains.to_vector()) * rng.uniform(0.6, 1.4, (n, layout.N_GAINS))
    ctrl = np.zeros((n, layout.N_CTRL))
    for _ in range(40):  # the filters converge to their steady state z = u (no derivative kick)
        ctrl = c.controller_step(ctrl, x, ref, gains)[0]
    return [ctrl, x, ref, gains]


def envelope_inputs(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    x = envelope_state(rng, n)
    ports = (("ctrl_state", layout.N_CTRL), ("x_meas", 12), ("ref", layout.N_REF), ("gains", layout.N_GAINS))
    return [port_sample(p, k, rng, n, x) for p, k in ports]


@pytest.mark.parametrize("regime", ["near_hover", "envelope"])
def test_float_target_within_rounding_bound(
    regime: str, backends: dict[str, Backend], target: TargetController
) -> None:
    """Float C vs double: within the first-order float rounding bound of each output.

    Tolerance.  In float every operation returns its exact result times (1 + d), |d| <= u = 2^-24,
    and every input is rounded once.  quadgen.codegen.errorbound propagates that through the
    controller's own expression graph in double: each value's bound is the sum of its arguments'
    bounds weighted by the local derivative (the conditioning: e.g. the filtered derivative
    N (u - z) with z ~ u multiplies the rounding of u by N = 100 and cancels, the mixer
    T_i = T/4 +- M_p/(4a) +- ... subtracts terms larger than T_i, 1/cos(theta) grows to 5.8 at 80 deg)
    plus u |result| of the operation itself (2 ulp for sinf/cosf/atan2f).  The bound is first order
    and worst-case (all roundings aligned), so the float result must lie within it; a factor 2 covers
    second-order terms and libm.  Near hover the bound on the motor thrusts is typically 7e-5 of the
    thrust ("about 1e-4 relative"), from u times a conditioning of ~1000.
    """
    rng = np.random.default_rng(7 if regime == "near_hover" else 8)
    c = backends["c"]
    args = near_hover(rng, N, c) if regime == "near_hover" else envelope_inputs(rng, N)
    ref = c.controller_step(*args)
    got = target.controller_step(*args)
    ir = collect().irs["controller_step"]
    values, bounds = float_error_bound(ir, [*args, PARAMS.to_vector()])
    np.testing.assert_allclose(values[1], ref[1], rtol=1e-12, atol=1e-12)  # the bound walks the same values
    e_psi = ref[2][:, AUX["e_psi"]]
    ok = np.abs(np.abs(e_psi) - np.pi) > 1e-3  # yaw wrap at +-pi: a branch flip, outside a first-order bound
    for k, what in enumerate(("ctrl_state_next", "T", "aux")):
        d, f, b = ref[k][ok], got[k][ok], bounds[k][ok]
        if what == "aux":
            flags = [AUX["saturated"], AUX["bad_input"]]
            keep = [i for i in range(layout.N_AUX) if i not in flags]
            d, f, b = d[:, keep], f[:, keep], b[:, keep]
        excess = np.abs(f - d) - 2 * b
        if what == "T":
            # The desaturating mixer puts a motor exactly on a clip edge (0 or Tmax) in exact arithmetic;
            # there the clip is a tie, a branch flip outside a first-order bound: a few float ulp of Tmax.
            at_edge = (np.abs(d) <= 1e-9 * TMAX) | (np.abs(d - TMAX) <= 1e-9 * TMAX)
            excess = np.where(at_edge, excess - 4 * U_FLOAT * TMAX, excess)
        assert excess.max() <= 0, f"{regime} {what}: float error exceeds twice its bound by {excess.max():.3g}"
    thrust = ref[1][ok]
    free = (thrust > 0.05 * TMAX) & (thrust < 0.95 * TMAX)
    rel = bounds[1][ok][free] / thrust[free]
    if regime == "near_hover":
        assert free.mean() > 0.8
        assert 1e-6 < np.median(rel) < 2e-4, np.median(rel)  # "about 1e-4" relative on motor commands
    assert np.max(np.abs(got[1] - ref[1])) < 1e-3 * TMAX
    # Saturation flags agree wherever no motor command lies within its bound of a clip edge.
    raw_margin = np.min(np.abs(ref[1]), axis=1) > 1e3 * U_FLOAT * TMAX
    same = got[2][:, AUX["saturated"]] == ref[2][:, AUX["saturated"]]
    assert same[raw_margin & ok].mean() > 0.999


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e35])
def test_non_finite_inputs_never_reach_the_motors(bad: float, backends: dict[str, Backend],
                                                  target: TargetController) -> None:
    rng = np.random.default_rng(11)
    n = 2000
    args = near_hover(rng, n, backends["c"])
    sizes = [a.shape[1] for a in args]
    which = rng.integers(0, 3, n)          # ctrl_state, x_meas or ref
    for i in range(n):
        k = int(which[i])
        args[k][i, rng.integers(0, sizes[k])] = bad
    for name, (state, thrust, aux, *rest) in (
        ("float target", target.controller_step(*args)),
        ("host c", backends["c"].controller_step(*args)),
        ("numpy", backends["numpy"].controller_step(*args)),
    ):
        assert np.all(np.isfinite(thrust)) and np.all(thrust >= 0), name
        assert np.all(thrust <= float(np.float32(TMAX))), name  # the float build clips at float(Tmax)
        assert np.all(np.isfinite(aux[:, [AUX[f"pwm{j}"] for j in range(1, 5)]])), name
        assert np.all(np.isfinite(state)), name
        # A NaN reference element means "not controlled" (PX4 trajectory_setpoint), not bad input.
        flagged = ~((which == 2) & np.isnan(bad))
        np.testing.assert_array_equal(aux[:, AUX["bad_input"]], flagged.astype(float), err_msg=name)
        if rest:
            assert np.array_equal((rest[0] & 2) != 0, flagged), "QUADGEN_STATUS_BAD_INPUT wrong"


def test_non_finite_gains_fly_the_default_gains_and_flag(
    target: TargetController, backends: dict[str, Backend]
) -> None:
    """The float step never flies an unusable gain: the compiled-in gains fly, QUADGEN_STATUS_GAINS_INVALID
    (bit 4) set (templates/c/quadgen_controller.c.j2; tests/test_c_input_contract.py for every gain)."""
    rng = np.random.default_rng(12)
    ctrl, x, ref, gains = near_hover(rng, 100, backends["c"])
    expect = target.controller_step(ctrl, x, ref, np.tile(PARAMS.gains.to_vector(), (100, 1)))
    gains[:, 7] = np.nan
    _, thrust, _, status = target.controller_step(ctrl, x, ref, gains)
    assert np.all(np.isfinite(thrust)) and np.all(status & 16) and np.array_equal(status ^ 16, expect[3])
    np.testing.assert_array_equal(thrust, expect[1])


def test_gains_from_action_falls_back_to_manual(target: TargetController) -> None:
    manual = np.tile(PARAMS.gains.to_vector(), (3, 1))
    action = np.array([[1.0, -1.0, 0.5, 0.0, 2.0], [np.nan] * 5, [0.0] * 5])
    gains, status = target.gains_from_action(manual, action, 0.4)
    tuned = list(layout.TUNED_INDEX)
    k0 = manual[0, tuned]
    np.testing.assert_allclose(gains[0, tuned], k0 * (1 + 0.4 * np.array([1, -1, 0.5, 0, 1])), rtol=1e-6)
    np.testing.assert_allclose(gains[1], manual[1], rtol=1e-7)
    assert list(status) == [0, 4, 0]
    _, status = target.gains_from_action(manual, action, float("nan"))
    assert np.all(status == 4)


# --- the small-batch path of the NumPy module (Python floats) ---------------------------------------


@pytest.mark.parametrize("fn", FUNCTION_NAMES)
def test_small_batches_take_the_float_path_and_agree(fn: str, backends: dict[str, Backend]) -> None:
    rng = np.random.default_rng(100 + FUNCTION_NAMES.index(fn))
    n = 5
    x = envelope_state(rng, n)
    ins, outs = backends["casadi"].signatures[fn]
    args = [port_sample(name, k, rng, n, x) for name, k in ins if name != "P"]
    ref = backends["casadi"].call(fn, *args)
    got = backends["numpy"].call(fn, *args)
    for (oname, _), g, r in zip(outs, got, ref, strict=True):
        assert g.flags.c_contiguous  # the float path stacks rows (the array path returns F-order views)
        _assert_close(g, r, f"numpy float path {fn}.{oname}")


def test_float_path_falls_back_where_python_floats_raise(backends: dict[str, Backend]) -> None:
    """math.sin(inf) raises in Python: the small batch is recomputed by the array code (IEEE NaN)."""
    x = np.zeros((2, layout.N_STATE))
    x[1, 6] = np.inf
    thrust, d = np.full((2, 4), 3.0), np.zeros((2, layout.N_DIST))
    got = backends["numpy"].plant_step(x, thrust, d)
    ref = backends["casadi"].plant_step(x, thrust, d)
    assert not got.flags.c_contiguous  # the array path answered
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_allclose(got[0], ref[0], rtol=1e-12)


@pytest.mark.parametrize("n", [3, 300])
def test_per_vehicle_parameters(n: int, backends: dict[str, Backend]) -> None:
    """P as (N, N_PARAMS): each vehicle its own mass and inertia, in the NumPy module and the host C."""
    import ctypes

    from quadgen.sim.engine.backend import NumpyBackend

    rng = np.random.default_rng(21)
    x = envelope_state(rng, n)
    thrust = rng.uniform(0, TMAX, (n, 4))
    d = port_sample("d", layout.N_DIST, rng, n, x)
    p = np.tile(PARAMS.to_vector(), (n, 1))
    p[:, 0] *= rng.uniform(0.8, 1.2, n)
    p[:, 2:5] *= rng.uniform(0.8, 1.2, (n, 1))
    casadi = backends["casadi"]
    ref = np.asarray(casadi.mapped("plant_step", n).call([x.T, thrust.T, d.T, p.T])[0].full()).T
    numpy_backend = backends["numpy"]
    assert isinstance(numpy_backend, NumpyBackend)
    _assert_close(numpy_backend.module.plant_step(x, thrust, d, p), ref, "numpy per-vehicle P")
    c = backends["c"]
    out = np.empty((n, layout.N_STATE))
    stride = np.array([layout.N_STATE, layout.N_MOTORS, layout.N_DIST, layout.N_PARAMS], dtype=np.intc)
    arrays = [np.ascontiguousarray(a) for a in (x, thrust, d, p)]
    c._lib.quadgen_host_plant_step_batch(  # type: ignore[attr-defined]
        n, *(ctypes.c_void_p(a.ctypes.data) for a in arrays), ctypes.c_void_p(stride.ctypes.data),
        ctypes.c_void_p(out.ctypes.data),
    )
    _assert_close(out, ref, "c per-vehicle P")
