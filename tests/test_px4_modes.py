"""The PX4 module's flight-mode logic without PX4 (quadgen_modes.c, no uORB; one source in
templates/c/quadgen_modes.*.j2, built by the module and by `quadgen sitl` from generated/c): compiled on the
host and driven through ctypes: the reference in every mode (setpoint, held heading turned by yawspeed,
the hold point of a mode quadgen does not fly or of a setpoint timeout, once), mc_pos_control's take-off
state machine and its Offboard take-off rule, and estimator resets moving what is held."""

from __future__ import annotations

import ctypes as C
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

#: Where the module (px4_app/.../CMakeLists.txt) and SITL build the unit from.
GENERATED_C = Path(__file__).resolve().parents[1] / "generated" / "c"
NAN = float("nan")
DISARMED, SPOOLUP, READY, RAMPUP, FLIGHT = 1, 2, 3, 4, 5
UNFLOWN, TIMEOUT, RAMP_START = 1, 2, 4


class Setpoint(C.Structure):
    _fields_ = [("position", C.c_float * 3), ("velocity", C.c_float * 3), ("acceleration", C.c_float * 3),
                ("yaw", C.c_float), ("yawspeed", C.c_float), ("timestamp_us", C.c_uint64)]


class Inputs(C.Structure):
    _fields_ = [("flown_mode", C.c_int32), ("offboard", C.c_int32), ("armed", C.c_int32), ("nav_state", C.c_int32),
                ("setpoint_fresh", C.c_int32), ("task_want_takeoff", C.c_int32), ("landed", C.c_int32),
                ("now_us", C.c_uint64), ("dt", C.c_float), ("spoolup_s", C.c_float), ("ramp_s", C.c_float)]


class Ref(C.Structure):
    _fields_ = [("position", C.c_float * 3), ("velocity", C.c_float * 3), ("acceleration", C.c_float * 3),
                ("yaw", C.c_float)]


class State(C.Structure):
    _fields_ = [("holding", C.c_int32), ("hold", C.c_float * 4), ("yaw_hold_valid", C.c_int32),
                ("yaw_hold", C.c_float), ("last_nav_state", C.c_int32), ("takeoff", C.c_int32),
                ("armed_since_us", C.c_uint64), ("ramp_progress", C.c_float)]


def build_modes_library(so: Path) -> C.CDLL:
    """quadgen_modes.c alone (no shim) compiled with gcc into ``so``, its functions declared on these
    structs: the test's own binding, independent of quadgen's (quadgen/deploy/sitl_modes.py)."""
    if shutil.which("gcc") is None:
        pytest.fail("host gcc not found (apt-get install gcc)")
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Wdouble-promotion", "-Wfloat-conversion",
                    "-ffp-contract=off", "-Werror", "-shared", "-fPIC", str(GENERATED_C / "quadgen_modes.c"), "-lm",
                    "-o", str(so)], check=True)
    lib = C.CDLL(str(so))
    lib.qg_modes_reference.restype = C.c_uint32
    lib.qg_modes_reference.argtypes = [C.POINTER(State), C.POINTER(Inputs), C.POINTER(Setpoint),
                                       C.POINTER(C.c_float * 3), C.c_float, C.POINTER(Ref)]
    lib.qg_modes_want_takeoff.restype = C.c_int32
    lib.qg_modes_want_takeoff.argtypes = [C.POINTER(Inputs), C.POINTER(Setpoint), C.c_float]
    lib.qg_modes_update_takeoff.restype = C.c_int32
    lib.qg_modes_update_takeoff.argtypes = [C.POINTER(State), C.POINTER(Inputs), C.c_int32, C.POINTER(C.c_uint32)]
    lib.qg_modes_shift.argtypes = [C.POINTER(State), C.c_float, C.c_float, C.c_float, C.c_float]
    lib.qg_modes_wrap_pi.restype = C.c_float
    lib.qg_modes_wrap_pi.argtypes = [C.c_float]
    return lib


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> C.CDLL:
    return build_modes_library(tmp_path_factory.mktemp("modes") / "libqgmodes.so")


def _state(lib: C.CDLL) -> State:
    s = State()
    lib.qg_modes_init(C.byref(s))
    return s


def _step(lib: C.CDLL, s: State, inp: Inputs, sp: Setpoint, pos: tuple[float, float, float], psi: float
          ) -> tuple[int, Ref]:
    ref = Ref()
    events = lib.qg_modes_reference(C.byref(s), C.byref(inp), C.byref(sp), C.byref((C.c_float * 3)(*pos)), psi,
                                    C.byref(ref))
    return events, ref


def test_a_flown_mode_takes_the_setpoint_and_holds_a_nan_yaw(lib: C.CDLL) -> None:
    s = _state(lib)
    sp = Setpoint((1.0, 2.0, -3.0), (0.5, 0.0, 0.0), (0.0, 0.1, 0.0), 0.3, NAN, 1)
    inp = Inputs(flown_mode=1, armed=1, nav_state=14, setpoint_fresh=1, dt=0.1)
    ev, ref = _step(lib, s, inp, sp, (0.0, 0.0, -2.0), 0.1)
    assert ev == 0 and list(ref.position) == pytest.approx([1.0, 2.0, -3.0]) and ref.yaw == pytest.approx(0.3)
    assert list(ref.velocity) == pytest.approx([0.5, 0.0, 0.0]) and ref.acceleration[1] == pytest.approx(0.1)
    sp.yaw, sp.yawspeed = NAN, 1.0                  # NaN yaw: the heading now, turned by yawspeed dt
    _, ref = _step(lib, s, inp, sp, (0.0, 0.0, -2.0), 3.1)
    assert ref.yaw == pytest.approx(lib.qg_modes_wrap_pi(3.2), abs=1e-6) and ref.yaw < 0   # wrapped into [-pi, pi)
    _, ref = _step(lib, s, inp, sp, (0.0, 0.0, -2.0), 0.0)    # the measured heading no longer matters
    assert ref.yaw == pytest.approx(lib.qg_modes_wrap_pi(3.3), abs=1e-6)


def test_a_mode_not_flown_or_a_timeout_holds_where_it_began_once(lib: C.CDLL) -> None:
    s = _state(lib)
    sp = Setpoint((1.0, 2.0, -3.0), (0.0,) * 3, (0.0,) * 3, 0.0, NAN, 1)
    flown = Inputs(flown_mode=1, armed=1, nav_state=14, setpoint_fresh=1, dt=0.0025)
    _step(lib, s, flown, sp, (0.0, 0.0, -2.0), 0.0)
    stab = Inputs(flown_mode=0, armed=1, nav_state=15, setpoint_fresh=1, dt=0.0025)     # Stabilized
    ev, ref = _step(lib, s, stab, sp, (0.4, 0.5, -2.2), 0.7)
    assert ev == UNFLOWN and list(ref.position) == pytest.approx([0.4, 0.5, -2.2]) and ref.yaw == pytest.approx(0.7)
    assert all(math.isnan(v) for v in (*ref.velocity, *ref.acceleration))   # position control of the hold
    ev, ref = _step(lib, s, stab, sp, (9.0, 9.0, -9.0), 0.0)
    assert ev == 0 and list(ref.position) == pytest.approx([0.4, 0.5, -2.2])  # latched, no second message
    late = Inputs(flown_mode=1, armed=1, nav_state=15, setpoint_fresh=0, dt=0.0025)    # flown, stale setpoint
    s2 = _state(lib)
    _step(lib, s2, Inputs(flown_mode=1, armed=1, nav_state=4, setpoint_fresh=1), sp, (0.0, 0.0, -2.0), 0.0)
    late.nav_state = 4
    ev, ref = _step(lib, s2, late, sp, (NAN, NAN, -2.0), NAN)
    assert ev == TIMEOUT and math.isnan(ref.position[0]) and ref.velocity[0] == 0.0 and math.isnan(ref.velocity[2])
    ev, _ = _step(lib, s2, late, sp, (NAN, NAN, -2.0), NAN)
    assert ev == 0                                    # one message per hold
    lib.qg_modes_shift(C.byref(s), 1.0, -1.0, 0.5, 0.2)   # an estimator reset moves the hold point
    _, ref = _step(lib, s, stab, sp, (0.0, 0.0, 0.0), 0.0)
    assert list(ref.position) == pytest.approx([1.4, -0.5, -1.7]) and ref.yaw == pytest.approx(0.9)


def test_takeoff_state_machine_as_mc_pos_control(lib: C.CDLL) -> None:
    s = _state(lib)
    ev = C.c_uint32(0)
    inp = Inputs(armed=1, now_us=1_000_000, dt=0.1, spoolup_s=1.0, ramp_s=0.5)
    assert lib.qg_modes_update_takeoff(C.byref(s), C.byref(inp), 1, C.byref(ev)) == SPOOLUP
    inp.now_us = 1_900_000
    assert lib.qg_modes_update_takeoff(C.byref(s), C.byref(inp), 1, C.byref(ev)) == SPOOLUP
    inp.now_us = 2_000_000
    assert lib.qg_modes_update_takeoff(C.byref(s), C.byref(inp), 0, C.byref(ev)) == READY and ev.value == 0
    got = [lib.qg_modes_update_takeoff(C.byref(s), C.byref(inp), 1, C.byref(ev)) for _ in range(6)]
    assert got == [RAMPUP] * 4 + [FLIGHT] * 2 and ev.value == RAMP_START     # 0.5 s ramp at dt 0.1
    inp.landed = 1
    assert lib.qg_modes_update_takeoff(C.byref(s), C.byref(inp), 0, C.byref(ev)) == READY
    inp.armed = 0
    assert lib.qg_modes_update_takeoff(C.byref(s), C.byref(inp), 1, C.byref(ev)) == DISARMED


def test_offboard_takeoff_rule(lib: C.CDLL) -> None:
    """An upward position (above the vehicle), velocity or acceleration setpoint under 1 s old; other modes:
    the flight task's wish; nothing without a fresh setpoint in a flown mode."""
    sp = Setpoint((NAN,) * 3, (NAN,) * 3, (NAN,) * 3, NAN, NAN, 5_000_000)
    off = Inputs(flown_mode=1, offboard=1, setpoint_fresh=1, now_us=5_500_000)
    sp.position[2] = -3.0
    assert lib.qg_modes_want_takeoff(C.byref(off), C.byref(sp), 0.0) == 1
    assert lib.qg_modes_want_takeoff(C.byref(off), C.byref(sp), -4.0) == 0       # below the vehicle
    sp.position[2], sp.velocity[2] = NAN, -0.5
    assert lib.qg_modes_want_takeoff(C.byref(off), C.byref(sp), 0.0) == 1
    off.now_us = 6_100_000                                                        # 1.1 s old
    assert lib.qg_modes_want_takeoff(C.byref(off), C.byref(sp), 0.0) == 0
    task = Inputs(flown_mode=1, offboard=0, setpoint_fresh=1, task_want_takeoff=1)
    assert lib.qg_modes_want_takeoff(C.byref(task), C.byref(sp), 0.0) == 1
    task.setpoint_fresh = 0
    assert lib.qg_modes_want_takeoff(C.byref(task), C.byref(sp), 0.0) == 0
    for a in (4.0, -4.0, 1e30, -3.141592653589793):
        w = lib.qg_modes_wrap_pi(a)
        assert -math.pi - 1e-6 <= w < math.pi + 1e-6


def test_wrap_pi_leaves_an_angle_in_range_alone_as_px4(lib: C.CDLL) -> None:
    """matrix::wrap_pi returns an angle already in [-pi, pi) unchanged (PX4's wrap_floating), so a heading
    held with a zero yawspeed stays exactly where it was latched, step after step."""
    for a in (0.1, 0.3, 1.0, -1.1377, 3.1, -3.14159):
        f = float(np.float32(a))
        assert lib.qg_modes_wrap_pi(f) == f
    s = _state(lib)
    sp = Setpoint((0.0, 0.0, -2.0), (NAN,) * 3, (NAN,) * 3, NAN, 0.0, 1)   # NaN yaw, yawspeed 0
    inp = Inputs(flown_mode=1, armed=1, nav_state=14, setpoint_fresh=1, dt=0.0025)
    held = float(np.float32(0.3))
    refs = {_step(lib, s, inp, sp, (0.0, 0.0, -2.0), held if k == 0 else 1.0)[1].yaw for k in range(4000)}
    assert refs == {held}
