"""The input contract of the generated flight C (templates/c/quadgen_controller.*.j2 and
templates/c/quadgen_autopilot.*.j2; docs/controller.md, "Input validity" and "Configuration check"),
for every named controller (quadgen.model.params.CONTROLLERS: the paper's and the deployed cascade,
flown by the same generated code with their parameters at run time).

- A reference that leaves an axis with nothing to control (its position, velocity and acceleration
  all NaN; an all-NaN reference) is bad input: QUADGEN_STATUS_BAD_INPUT, in the bare controller step
  and in the autopilot step.  A NaN element of an otherwise usable reference is "not controlled"
  (PX4 trajectory_setpoint, quadgen/model/layout.py REF) and is not flagged.
- The bare controller step validates its parameters and gains (quadgen_params_valid /
  quadgen_gains_valid): an unusable part flies its compiled-in default and is flagged, never NaN PWM.
- quadgen_autopilot_config_check refuses subnormal, non-finite, non-positive gains
  (QUADGEN_CONFIG_GAINS_INVALID) and gains outside the plausible box of quadgen/model/plausibility.py
  (QUADGEN_CONFIG_GAINS_OUT_OF_BOX), each with its reason; held tuned gains outside the agent's box
  k0 (1 +- a) of the configuration fly as the manual gains, flagged.

The driver below calls the generated C through ctypes on flat float arrays (layout order).
"""

from __future__ import annotations

import ctypes
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from quadgen.codegen import cbuild
from quadgen.codegen.cload import load_library
from quadgen.deploy import actor_export as ax
from quadgen.deploy import autopilot_export as apx
from quadgen.model import layout
from quadgen.model.params import CONTROLLERS, DEPLOYED, load_controller, load_params
from quadgen.model.plausibility import INPUT_BOUNDS

SHIM = r"""
#include <string.h>
#include "quadgen_autopilot.h"

uint32_t qgc_controller(const float *p, const float *g, const float *x, const float *r, float *state,
                        float *t, float *pwm);
uint32_t qgc_autopilot(const float *p, const float *g, float a, const float *x, const float *r, int agent,
                       const float *held_k, float *t, float *pwm);
uint32_t qgc_config_check(const float *p, const float *g, float a);
const char *qgc_config_reason(uint32_t bits);

uint32_t qgc_controller(const float *p, const float *g, const float *x, const float *r, float *state,
                        float *t, float *pwm)
{
    quadgen_params_t params;
    quadgen_gains_t gains;
    quadgen_measurement_t meas;
    quadgen_reference_t ref;
    quadgen_ctrl_state_t st;
    quadgen_output_t out;

    memcpy(&params, p, sizeof params);
    memcpy(&gains, g, sizeof gains);
    memcpy(&meas, x, sizeof meas);
    memcpy(&ref, r, sizeof ref);
    memcpy(&st, state, sizeof st);
    quadgen_controller_step(&params, &gains, &meas, &ref, &st, &out);
    memcpy(state, &st, sizeof st);
    memcpy(t, out.T, sizeof out.T);
    memcpy(pwm, out.pwm, sizeof out.pwm);
    return out.status;
}

static void qgc_config(const float *p, const float *g, float a, quadgen_autopilot_config_t *cfg)
{
    quadgen_autopilot_config_default(cfg);
    memcpy(&cfg->params, p, sizeof cfg->params);
    memcpy(&cfg->manual, g, sizeof cfg->manual);
    cfg->a = a;
    cfg->actor_enabled = 0u;
}

/* One autopilot step from init: the agent step (agent != 0) or a controller step alone; held_k
 * (when not NULL) replaces the held tuned gains first (a corrupted or stale hold). */
uint32_t qgc_autopilot(const float *p, const float *g, float a, const float *x, const float *r, int agent,
                       const float *held_k, float *t, float *pwm)
{
    quadgen_autopilot_config_t cfg;
    quadgen_autopilot_state_t s;
    quadgen_measurement_t meas;
    quadgen_reference_t ref;
    quadgen_output_t out;
    uint32_t status;

    qgc_config(p, g, a, &cfg);
    memcpy(&meas, x, sizeof meas);
    memcpy(&ref, r, sizeof ref);
    quadgen_autopilot_init(&cfg, &s);
    if (!agent) {
        s.phase = 1u;
    }
    if (held_k != NULL) {
        memcpy(s.k, held_k, sizeof s.k);
    }
    status = quadgen_autopilot_step(&cfg, &s, &meas, &ref, &out);
    memcpy(t, out.T, sizeof out.T);
    memcpy(pwm, out.pwm, sizeof out.pwm);
    return status;
}

uint32_t qgc_config_check(const float *p, const float *g, float a)
{
    quadgen_autopilot_config_t cfg;
    qgc_config(p, g, a, &cfg);
    return quadgen_autopilot_config_check(&cfg);
}

const char *qgc_config_reason(uint32_t bits)
{
    return quadgen_autopilot_config_reason(bits);
}
"""

F32 = np.float32
HOVER = np.zeros(layout.N_STATE, dtype=F32)
HOVER[2] = -2.0
REF = np.zeros(layout.N_REF, dtype=F32)
REF[2] = -2.0


def _bit(header: str, name: str) -> int:
    """The value of a ``#define NAME ((uint32_t)1u << k)`` of a generated header (0 if absent)."""
    for line in header.splitlines():
        if line.startswith(f"#define {name} ((uint32_t)1u << "):
            return 1 << int(line.split("<<", 1)[1].split(")", 1)[0])
    return 0


class Driver:
    """The generated C through the shim above."""

    def __init__(self, lib: ctypes.CDLL, headers: dict[str, str]) -> None:
        self.lib = lib
        self.h = headers

    def bit(self, name: str) -> int:
        return _bit(self.h["quadgen_controller.h"], name) or _bit(self.h["quadgen_autopilot.h"], name)

    def controller(self, p, g, x=HOVER, r=REF, state=None) -> tuple[int, np.ndarray, np.ndarray]:
        st = np.zeros(layout.N_CTRL, dtype=F32) if state is None else np.array(state, dtype=F32)
        t, pwm = np.zeros(4, dtype=F32), np.zeros(4, dtype=F32)
        status = self.lib.qgc_controller(*(np.ascontiguousarray(v, dtype=F32).ctypes.data for v in (p, g, x, r)),
                                         st.ctypes.data, t.ctypes.data, pwm.ctypes.data)
        return int(status), t, pwm

    def autopilot(self, p, g, a, x=HOVER, r=REF, agent=False, held_k=None) -> tuple[int, np.ndarray, np.ndarray]:
        t, pwm = np.zeros(4, dtype=F32), np.zeros(4, dtype=F32)
        k = None if held_k is None else np.ascontiguousarray(held_k, dtype=F32)
        status = self.lib.qgc_autopilot(*(np.ascontiguousarray(v, dtype=F32).ctypes.data for v in (p, g)),
                                        ctypes.c_float(a), *(np.ascontiguousarray(v, dtype=F32).ctypes.data
                                                             for v in (x, r)),
                                        int(agent), None if k is None else k.ctypes.data, t.ctypes.data,
                                        pwm.ctypes.data)
        return int(status), t, pwm

    def config_check(self, p, g, a) -> int:
        return int(self.lib.qgc_config_check(*(np.ascontiguousarray(v, dtype=F32).ctypes.data for v in (p, g)),
                                             ctypes.c_float(a)))

    def reason(self, bits: int) -> str:
        return self.lib.qgc_config_reason(bits).decode()

    def gain_law(self, k0, n, a) -> np.ndarray:
        """quadgen_gain_law (eq 22, generated from quadgen/model/gains.py)."""
        k = np.zeros(layout.N_TUNED, dtype=F32)
        self.lib.quadgen_gain_law(np.ascontiguousarray(k0, dtype=F32).ctypes.data,
                                  np.ascontiguousarray(n, dtype=F32).ctypes.data, ctypes.c_float(a), k.ctypes.data)
        return k


@pytest.fixture(scope="module")
def c() -> Driver:
    with tempfile.TemporaryDirectory(prefix="quadgen-contract-") as tmp:
        d = Path(tmp)
        paths = apx.stage_sources(d, ax.random_actor_arrays(0), actor_source="random actor (seed 0)")
        (d / "qgc_shim.c").write_text(SHIM)
        sources = [paths[n] for n in ("quadgen_controller.c", "quadgen_actor.c", "quadgen_autopilot.c")]
        lib = cbuild.build_shared("quadgen_contract_test", [*sources, d / "qgc_shim.c"],
                                  flags=cbuild.FLIGHT_HOST_FLAGS, include_dirs=[d])
        headers = {n: paths[n].read_text() for n in ("quadgen_controller.h", "quadgen_autopilot.h")}
    ptr, u32, f32 = ctypes.c_void_p, ctypes.c_uint32, ctypes.c_float
    sig = {
        "qgc_controller": ([ptr] * 7, u32),
        "qgc_autopilot": ([ptr, ptr, f32, ptr, ptr, ctypes.c_int, ptr, ptr, ptr], u32),
        "qgc_config_check": ([ptr, ptr, f32], u32),
        "qgc_config_reason": ([u32], ctypes.c_char_p),
        "quadgen_gain_law": ([ptr, ptr, f32, ptr], None),
    }
    return Driver(load_library(lib, sig), headers)


@pytest.fixture(scope="module", params=CONTROLLERS)
def controller(request) -> tuple[str, np.ndarray, np.ndarray, float]:
    """(name, P, gains, a) of each named controller, as float32 vectors in layout order."""
    p = load_controller(request.param)
    return (request.param, p.to_vector().astype(F32), p.gains.to_vector().astype(F32),
            float(p.agent.gain_law_a))


def _ref(**elements: float) -> np.ndarray:
    r = REF.copy()
    for name, v in elements.items():
        r[layout.REF.index(name)] = v
    return r


def _motors_ok(t: np.ndarray, pwm: np.ndarray, tmax: float) -> bool:
    return bool(np.all(np.isfinite(t)) and np.all((t >= 0) & (t <= tmax))
                and np.all(np.isfinite(pwm)) and np.all((pwm >= 1000) & (pwm <= 2000)))


# ------------------------------------------------------------------------------ references

AXES = {"x": ("x_r", "vx_r", "ax_r"), "y": ("y_r", "vy_r", "ay_r"), "z": ("z_r", "vz_r", "az_r")}
#: References that leave an axis with nothing to control: bad input.
UNUSABLE_REFS = {
    "all NaN": {n: math.nan for n in layout.REF},
    **{f"{axis} axis NaN": dict.fromkeys(names, math.nan) for axis, names in AXES.items()},
    "pose NaN, feed-forward NaN": {n: math.nan for n in layout.REF if n != "psi_r"},
}
#: NaN elements of a usable reference ("not controlled", PX4 trajectory_setpoint): not bad input.
USABLE_NAN_REFS = {
    "x_r NaN (velocity given)": {"x_r": math.nan},
    "z_r NaN (velocity given)": {"z_r": math.nan},
    "psi_r NaN (hold heading)": {"psi_r": math.nan},
    "position NaN (velocity control)": {"x_r": math.nan, "y_r": math.nan, "z_r": math.nan},
    "acceleration NaN (PX4 default)": {"ax_r": math.nan, "ay_r": math.nan, "az_r": math.nan},
    "acceleration only on z": {"z_r": math.nan, "vz_r": math.nan},
}


@pytest.mark.parametrize("case", list(UNUSABLE_REFS))
def test_unusable_reference_is_bad_input(c, controller, case):
    """An axis without position, velocity or acceleration reference sets BAD_INPUT in the bare
    controller step and in the autopilot step (with and without its agent step); motors stay sane."""
    _, p, g, a = controller
    r = _ref(**UNUSABLE_REFS[case])
    bad = c.bit("QUADGEN_STATUS_BAD_INPUT")
    status, t, pwm = c.controller(p, g, r=r)
    assert status & bad, f"{case}: controller step status {status:#x}"
    assert _motors_ok(t, pwm, float(p[layout.PARAMS.index("Tmax")]))
    for agent in (False, True):
        status, t, pwm = c.autopilot(p, g, a, r=r, agent=agent)
        assert status & bad, f"{case}: autopilot status {status:#x} (agent step {agent})"
        assert _motors_ok(t, pwm, float(p[layout.PARAMS.index("Tmax")]))


@pytest.mark.parametrize("case", list(USABLE_NAN_REFS))
def test_not_controlled_reference_is_not_bad_input(c, controller, case):
    """A NaN element of a reference that still commands every axis means "not controlled": no flag."""
    _, p, g, a = controller
    r = _ref(**USABLE_NAN_REFS[case])
    bad = c.bit("QUADGEN_STATUS_BAD_INPUT")
    status, _, _ = c.controller(p, g, r=r)
    assert not status & bad, f"{case}: {status:#x}"
    status, _, _ = c.autopilot(p, g, a, r=r)
    assert not status & bad, f"{case}: {status:#x}"


# ------------------------------------------------------------------------------ bare step, parameters

BAD_VALUES = {"zero": 0.0, "negative": -1.0, "NaN": math.nan, "inf": math.inf, "subnormal": 1e-40}


@pytest.mark.parametrize("value", list(BAD_VALUES))
@pytest.mark.parametrize("name", [n for n in layout.PARAMS if n != "quadratic_pwm"])
def test_bare_controller_step_refuses_unusable_params(c, controller, name, value):
    """Every parameter component unusable (Tmax = 0 or NaN, a NaN mass, ...): the bare controller step
    flies the compiled-in defaults (exactly their output) and flags it; never NaN PWM."""
    _, p, g, _ = controller
    bad_p = p.copy()
    bad_p[layout.PARAMS.index(name)] = BAD_VALUES[value]
    flag = c.bit("QUADGEN_STATUS_PARAMS_INVALID")
    assert flag, "quadgen_controller.h has no QUADGEN_STATUS_PARAMS_INVALID"
    default_p = load_controller("paper").to_vector().astype(F32)
    status, t, pwm = c.controller(bad_p, g)
    expect_status, expect_t, expect_pwm = c.controller(default_p, g)
    assert status & flag and status & ~flag == expect_status, f"{name} = {value}: {status:#x}"
    np.testing.assert_array_equal(t, expect_t)
    np.testing.assert_array_equal(pwm, expect_pwm)


def test_bare_controller_step_refuses_inconsistent_params(c, controller):
    """tilt_max at 90 degrees, quadratic_pwm not 0 or 1, 4 Tmax below the weight: flagged, defaults."""
    _, p, g, _ = controller
    flag = c.bit("QUADGEN_STATUS_PARAMS_INVALID")
    for name, v in (("tilt_max", 0.5 * math.pi), ("quadratic_pwm", 0.5), ("quadratic_pwm", math.nan),
                    ("Tmax", 0.2 * float(p[layout.PARAMS.index("m")]) * 9.81)):
        bad_p = p.copy()
        bad_p[layout.PARAMS.index(name)] = v
        status, t, pwm = c.controller(bad_p, g)
        assert status & flag, f"{name} = {v}: {status:#x}"
        assert _motors_ok(t, pwm, 8.43)


@pytest.mark.parametrize("value", list(BAD_VALUES))
def test_bare_controller_step_refuses_unusable_gains(c, controller, value):
    """An unusable gain (each of them; a NaN k_P1,z flew full thrust): the bare step flies the
    compiled-in default gains (exactly their output) and flags QUADGEN_STATUS_GAINS_INVALID."""
    _, p, g, _ = controller
    flag = c.bit("QUADGEN_STATUS_GAINS_INVALID")
    assert flag, "quadgen_controller.h has no QUADGEN_STATUS_GAINS_INVALID"
    default_g = load_controller("paper").gains.to_vector().astype(F32)
    expect_status, expect_t, expect_pwm = c.controller(p, default_g)
    for i, name in enumerate(layout.GAINS):
        if name in layout.INTEGRAL_GAINS and value == "zero":
            continue  # zero integral gain: no integral action, valid
        bad_g = g.copy()
        bad_g[i] = BAD_VALUES[value]
        status, t, pwm = c.controller(p, bad_g)
        assert status & flag and status & ~flag == expect_status, f"{name} = {value}: {status:#x}"
        np.testing.assert_array_equal(t, expect_t)
        np.testing.assert_array_equal(pwm, expect_pwm)


def test_bare_controller_step_valid_config_unflagged(c, controller):
    """A valid configuration raises neither flag (and the output is the controller's own)."""
    _, p, g, _ = controller
    status, t, pwm = c.controller(p, g)
    assert not status & (c.bit("QUADGEN_STATUS_PARAMS_INVALID") | c.bit("QUADGEN_STATUS_GAINS_INVALID")
                         | c.bit("QUADGEN_STATUS_BAD_INPUT"))
    assert _motors_ok(t, pwm, float(p[layout.PARAMS.index("Tmax")]))


# ------------------------------------------------------------------------------ configuration check


@pytest.mark.parametrize("value", list(BAD_VALUES))
def test_config_check_refuses_unusable_gains(c, controller, value):
    """Subnormal (1e-40 flies as zero), non-finite and non-positive manual gains fail the check with
    QUADGEN_CONFIG_GAINS_INVALID and its reason; the autopilot flies the defaults, CONFIG_FALLBACK."""
    _, p, g, a = controller
    invalid = c.bit("QUADGEN_CONFIG_GAINS_INVALID")
    assert c.config_check(p, g, a) == 0
    for i, name in enumerate(layout.GAINS):
        if name in layout.INTEGRAL_GAINS and value == "zero":
            continue
        bad_g = g.copy()
        bad_g[i] = BAD_VALUES[value]
        bits = c.config_check(p, bad_g, a)
        assert bits == invalid, f"{name} = {value}: {bits:#x}"
        assert "manual gains" in c.reason(bits)
        status, t, pwm = c.autopilot(p, bad_g, a)
        assert status & c.bit("QUADGEN_AUTOPILOT_CONFIG_FALLBACK")
        assert _motors_ok(t, pwm, 8.43)


def test_config_check_refuses_gains_outside_the_box(c, controller):
    """A valid manual gain outside the plausible box of quadgen/model/plausibility.py (x0.1 .. x10 of the
    nominal controller's; an integral gain up to x10 of the deployed one's) fails with
    QUADGEN_CONFIG_GAINS_OUT_OF_BOX and its reason; the autopilot flies the defaults (CONFIG_FALLBACK)."""
    _, p, g, a = controller
    box = c.bit("QUADGEN_CONFIG_GAINS_OUT_OF_BOX")
    assert box, "quadgen_autopilot.h has no QUADGEN_CONFIG_GAINS_OUT_OF_BOX"
    nominal = load_controller("paper").gains.to_vector()
    deployed = load_controller(DEPLOYED).gains.to_vector()
    for i, name in enumerate(layout.GAINS):
        ref = nominal[i] if nominal[i] > 0 else deployed[i]
        low, high = INPUT_BOUNDS["integral_gain" if name in layout.INTEGRAL_GAINS else "gain"].low, \
            INPUT_BOUNDS["integral_gain" if name in layout.INTEGRAL_GAINS else "gain"].high
        outside = [high * ref * 1.01, 1e29] + ([low * ref * 0.99, 1e-30] if low > 0 else [])
        for v in outside:
            bad_g = g.copy()
            bad_g[i] = v
            bits = c.config_check(p, bad_g, a)
            assert bits == box, f"{name} = {v:g}: {bits:#x}"
            assert "plausib" in c.reason(bits)
            status, t, pwm = c.autopilot(p, bad_g, a)
            assert status & c.bit("QUADGEN_AUTOPILOT_CONFIG_FALLBACK") and _motors_ok(t, pwm, 8.43)
        for v in (high * ref * 0.99, max(low, 0.0) * ref * 1.01):
            ok_g = g.copy()
            ok_g[i] = v
            assert c.config_check(p, ok_g, a) == 0, f"{name} = {v:g} is inside the box"


def test_named_controllers_and_px4_gains_pass_the_check(c):
    """Every named controller (the deployed cascade is the PX4 module's default QG_* gains) and the
    gains for PX4 SIH (quadgen/data/gains_px4.toml) lie within the box."""
    for name in CONTROLLERS:
        q = load_controller(name)
        assert c.config_check(q.to_vector().astype(F32), q.gains.to_vector().astype(F32),
                              q.agent.gain_law_a) == 0, name
    px4 = load_params(Path(__file__).parents[1] / "quadgen" / "data" / "gains_px4.toml")
    assert c.config_check(px4.to_vector().astype(F32), px4.gains.to_vector().astype(F32), 0.4) == 0


def test_config_check_each_failure_named(c, controller):
    """Parameters, gains, gain-law range and box each have their own bit and reason."""
    _, p, g, a = controller
    bits = {name: c.bit(f"QUADGEN_CONFIG_{name}") for name in
            ("PARAMS_INVALID", "GAINS_INVALID", "GAIN_LAW_INVALID", "GAINS_OUT_OF_BOX")}
    assert all(bits.values()) and len(set(bits.values())) == 4
    reasons = {name: c.reason(b) for name, b in bits.items()}
    assert len(set(reasons.values())) == 4 and "configuration ok" not in reasons.values()


def test_held_gains_outside_the_box_fly_the_manual_gains(c, controller):
    """Held tuned gains outside k0 (1 +- a) (a corrupted hold, or one from before a parameter update)
    are replaced by the manual gains and flagged (ACTOR_FALLBACK | GAIN_LAW_INVALID)."""
    _, p, g, a = controller
    k0 = g[list(layout.TUNED_INDEX)]
    flag = c.bit("QUADGEN_AUTOPILOT_GAIN_LAW_INVALID") | c.bit("QUADGEN_AUTOPILOT_ACTOR_FALLBACK")
    base_status, base_t, _ = c.autopilot(p, g, a)
    for j in range(layout.N_TUNED):
        for v in (0.0, 1e-40, float(k0[j]) * (1 - a) * 0.5, float(k0[j]) * (1 + a) * 2, math.nan):
            k = k0.copy()
            k[j] = v
            status, t, pwm = c.autopilot(p, g, a, held_k=k)
            assert status & flag == flag, f"{layout.TUNED_GAINS[j]} held at {v}: {status:#x}"
            np.testing.assert_array_equal(t, base_t)
    # Inside the box (its corners included): flown as held, unflagged.
    for n in (-1.0, 1.0):
        k = (k0 * (F32(1) + F32(a) * F32(n))).astype(F32)
        status, _, _ = c.autopilot(p, g, a, held_k=k)
        assert not status & flag, f"corner n = {n}: {status:#x}"


def test_held_box_corners_are_the_generated_gain_law(c):
    """The autopilot's box of the held gains is exactly the generated gain law's k0 (1 + a n) at
    n = -1 and n = +1 (its corners are written out in C for speed): the law's corner gains fly
    unflagged, the next float beyond either corner is replaced, for random manual gains and a."""
    rng = np.random.default_rng(5)
    p = load_controller("paper")
    pv = p.to_vector().astype(F32)
    flag = c.bit("QUADGEN_AUTOPILOT_GAIN_LAW_INVALID")
    nominal = p.gains.to_vector()
    for _ in range(300):
        g = (nominal * rng.uniform(0.2, 5.0, layout.N_GAINS)).astype(F32)
        a = float(F32(rng.uniform(0.0, 0.999)))
        k0 = g[list(layout.TUNED_INDEX)]
        lo = c.gain_law(k0, -np.ones(layout.N_TUNED), a)
        hi = c.gain_law(k0, np.ones(layout.N_TUNED), a)
        for corner in (lo, hi):
            status, _, _ = c.autopilot(pv, g, a, held_k=corner)
            assert not status & flag, (g, a)
        j = int(rng.integers(layout.N_TUNED))
        below, above = lo.copy(), hi.copy()
        below[j] = np.nextafter(lo[j], F32(0))
        above[j] = np.nextafter(hi[j], F32(np.inf))
        for k in (below, above):
            status, _, _ = c.autopilot(pv, g, a, held_k=k)
            assert status & flag, (g, a, j)
