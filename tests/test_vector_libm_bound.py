"""The host C with glibc's vector sin/cos (``load_backend("c", exact=False)``, libmvec) against the exact
build: every registry function with a sin or cos, over the flight envelope, within a first-order
error bound derived from the expression graph (quadgen.codegen.errorbound), not a flat tolerance.

Bound.  libmvec's sin and cos are within 4 ulp of the exact result (glibc's libmvec documentation:
"tested to pass 4-ulp maximum relative error criterion on their domains"), glibc's scalar ones
within 1 ulp; an ulp of r is at most 2u|r| (u = 2^-53).  errorbound walks the function once in double
and bounds each build's distance to exact arithmetic: every operation rounds (u |result|), a libm
call adds ``libm_ulps * u |result|`` (8 for the vector build's 4 ulp, 2 for the scalar build's 1
ulp), and the errors of the arguments propagate through the local derivatives.  The two builds
then differ by at most the sum of their bounds.  A branch that flips
(a motor command exactly on its clip edge in one build and a few ulp inside in the other) is
outside a first-order bound: there the difference is allowed the few ulp of Tmax that it is.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.codegen import cbuild
from quadgen.codegen.errorbound import float_error_bound
from quadgen.codegen.render import collect
from quadgen.model import FUNCTION_NAMES, layout, load_params
from quadgen.sim.engine.backend import load_backend
from tests.test_codegen_equivalence import envelope_state, port_sample

PARAMS = load_params()
N = 10_000
U = 2.0**-53
#: libm error in units of u |result| (an ulp is at most 2u |result|): libmvec 4 ulp, scalar glibc 1 ulp.
VECTOR_LIBM, SCALAR_LIBM = 8.0, 2.0
IRS = collect().irs
TRIG = [fn for fn in FUNCTION_NAMES if any(n.op in ("sin", "cos") for n in IRS[fn].nodes)]
THRUSTS = {"T", "T_cmd", "motors_next"}
TMAX = PARAMS.vehicle.Tmax

pytestmark = pytest.mark.skipif(
    not cbuild.libmvec_available(cbuild.find_compiler(), cbuild.NATIVE_FLAGS), reason="no libmvec on this machine")


@pytest.fixture(scope="module")
def builds():
    return load_backend("c", PARAMS), load_backend("c", PARAMS, exact=False)


def test_the_trigonometric_functions_are_covered():
    assert {"plant_step", "controller_step", "closed_loop_step", "observation_tracking"} <= set(TRIG)


@pytest.mark.parametrize("fn", TRIG)
def test_vector_libm_within_the_derived_bound(fn, builds):
    exact, fast = builds
    rng = np.random.default_rng(FUNCTION_NAMES.index(fn))
    ins, outs = exact.signatures[fn]
    x = envelope_state(rng, N)
    args = [port_sample(name, k, rng, N, x) for name, k in ins if name != "P"]
    full = [*args, PARAMS.to_vector()] if any(name == "P" for name, _ in ins) else args
    values, scalar = float_error_bound(IRS[fn], full, U, SCALAR_LIBM)
    _, vector = float_error_bound(IRS[fn], full, U, VECTOR_LIBM)
    want, got = exact.call(fn, *args), fast.call(fn, *args)
    differ = 0
    for (name, _), w, g, v, b1, b2 in zip(outs, want, got, values, scalar, vector, strict=True):
        np.testing.assert_allclose(v, w, rtol=1e-12, atol=1e-12)  # the bound walks the same values
        assert np.array_equal(np.isfinite(w), np.isfinite(g)), name
        fin = np.isfinite(w)
        diff = np.abs(g - w)[fin]
        bound = (b1 + b2)[fin]
        if name in THRUSTS:  # a clip tie (0 or Tmax) is a branch flip: a few ulp of Tmax
            edge = (np.abs(w[fin]) <= 1e-9 * TMAX) | (np.abs(w[fin] - TMAX) <= 1e-9 * TMAX)
            bound = np.where(edge, bound + 4 * U * TMAX, bound)
        excess = diff - bound
        assert excess.max() <= 0, f"{fn}.{name}: exceeds its bound by {excess.max():.3g} (diff {diff.max():.3g})"
        differ += int(np.count_nonzero(diff))
    if fn in ("plant_step", "closed_loop_step", "controller_step"):
        assert differ > 0  # the builds do differ: the bound is what keeps them together


def test_the_bound_is_tight_enough_to_mean_something(builds):
    """Near hover the bound on the next state is a few ulp of it: not a loose tolerance."""
    exact, _ = builds
    rng = np.random.default_rng(3)
    x = envelope_state(rng, N)
    ins, _ = exact.signatures["plant_step"]
    args = [port_sample(name, k, rng, N, x) for name, k in ins if name != "P"]
    values, scalar = float_error_bound(IRS["plant_step"], [*args, PARAMS.to_vector()], U, SCALAR_LIBM)
    _, vector = float_error_bound(IRS["plant_step"], [*args, PARAMS.to_vector()], U, VECTOR_LIBM)
    rel = (scalar[0] + vector[0]) / np.maximum(np.abs(values[0]), 1.0)
    assert np.median(rel[:, 0:layout.N_STATE]) < 1e-13
