"""The PX4 module's flight-mode unit in ``quadgen sitl``: the reference the autopilot flies is the one
``QuadgenRl::reference()`` builds, by the same C.

The unit (``generated/c/quadgen_modes.c``, rendered from its one source
``templates/c/quadgen_modes.c.j2``; the PX4 module compiles the same file) is built for the host with
its shim (``generated/c/host/quadgen_modes_shim.c``) through :mod:`quadgen.codegen.cbuild` (the
flight code's strict flags) and called through ctypes once per controller step.  Around it, what the
module's glue does (px4_app/.../QuadgenRl.cpp), for a vehicle armed in Offboard:

- the mode inputs: position control enabled (a mode quadgen flies), Offboard, armed, nav_state
  OFFBOARD; ``dt`` the controller period;
- the setpoint: the latest trajectory_setpoint received (:class:`quadgen.deploy.sitl_setpoints.SetpointStream`),
  fresh while younger than QG_SP_TIMEOUT (``update_inputs``: ``now < timestamp + max(QG_SP_TIMEOUT, 0.1 s)``);
  before the first one there is none (PX4: timestamp 0), so the unit holds;
- the measured position and heading: the measurement the controller gets this step.

The reference of the step is the unit's output (``qg_modes_ref_t`` in the layout of
:data:`quadgen.model.layout.REF`).  The take-off state machine and the estimator-reset shifts of the
unit are not flown here: ``quadgen sitl`` starts on the ground in the reference's hands and has no
estimator (docs/px4_sih.md, "What quadgen sitl shares with the module").
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from quadgen.codegen import cbuild
from quadgen.codegen.cload import load_library
from quadgen.codegen.paths import generated_dir
from quadgen.codegen.px4_module_params import param_for
from quadgen.deploy.sitl_setpoints import N_SP, SetpointStream
from quadgen.model import layout

#: vehicle_status.nav_state of Offboard (PX4's NAVIGATION_STATE_OFFBOARD).
NAV_STATE_OFFBOARD = 14
#: QG_SP_TIMEOUT: its default (the module's parameter description, generated/px4/module.yaml) and the
#: floor the module puts under it.
SP_TIMEOUT_S = float(param_for("sp_timeout").default)
SP_TIMEOUT_FLOOR_S = 0.1
#: Events of qg_modes_reference (QG_MODES_* of quadgen_modes.h).
EVENTS: dict[int, str] = {1: "unflown_mode", 2: "setpoint_timeout", 4: "ramp_start"}
#: The measured pose the unit takes: x, y, z (NED) and the heading psi, from the state layout.
POSE: tuple[int, ...] = tuple(layout.STATE.index(k) for k in ("x", "y", "z", "psi"))


def modes_library() -> Path:
    """The shared library of the flight-mode unit and its host shim (built once, cached)."""
    gen = generated_dir() / "c"
    return cbuild.build_shared("quadgen_modes_host", [gen / "quadgen_modes.c", gen / "host" / "quadgen_modes_shim.c"],
                               [gen / "quadgen_modes.h"], cbuild.FLIGHT_HOST_FLAGS)


class OffboardModes:
    """``qg_modes_reference`` as the module calls it, armed in Offboard (see the module docstring)."""

    def __init__(self, stream: SetpointStream, dt: float, sp_timeout_s: float = SP_TIMEOUT_S) -> None:
        i32, u64, ptr = ctypes.c_int32, ctypes.c_uint64, ctypes.c_void_p
        self._lib = load_library(modes_library(), {
            "quadgen_modes_host_state_size": ([], ctypes.c_int64),
            "quadgen_modes_host_init": ([ptr], None),
            "quadgen_modes_host_reference": ([ptr, i32, i32, i32, i32, i32, u64, ctypes.c_double, ptr, u64, ptr, ptr],
                                             ctypes.c_uint32),
        })
        self._state = ctypes.create_string_buffer(int(self._lib.quadgen_modes_host_state_size()))
        self._fn = self._lib.quadgen_modes_host_reference
        self.stream, self.dt = stream, float(dt)
        self.timeout_us = int(round(max(float(sp_timeout_s), SP_TIMEOUT_FLOOR_S) * 1e6))
        self._sp = np.ascontiguousarray(stream.sp, dtype=float)
        self._none = np.full(N_SP, np.nan)
        self._pose = np.zeros(len(POSE))
        self._ref = np.zeros(layout.N_REF)
        self.event_counts = dict.fromkeys(EVENTS.values(), 0)
        self.reset()

    def reset(self) -> None:
        """qg_modes_init: nothing held, nothing latched; the event counts from zero."""
        self._lib.quadgen_modes_host_init(self._state)
        self.event_counts = dict.fromkeys(EVENTS.values(), 0)

    def fresh(self, i: int, now_us: int) -> bool:
        """Whether setpoint ``i`` (-1: none received) is fresh at ``now_us`` (QuadgenRl::update_inputs)."""
        return i >= 0 and now_us < int(self.stream.t_us[i]) + self.timeout_us

    def step(self, now_us: int, i: int, meas: np.ndarray) -> tuple[int, np.ndarray]:
        """The reference (N_REF,) of the controller step at ``now_us`` with setpoint ``i`` the latest
        received (-1: none) and ``meas`` the step's measurement (N_STATE,); and the unit's events."""
        sp = self._sp[i] if i >= 0 else self._none
        ts = int(self.stream.t_us[i]) if i >= 0 else 0
        self._pose[:] = np.asarray(meas, dtype=float)[list(POSE)]
        events = int(self._fn(self._state, 1, 1, 1, NAV_STATE_OFFBOARD, int(self.fresh(i, now_us)), int(now_us),
                              self.dt, sp.ctypes.data, ts, self._pose.ctypes.data, self._ref.ctypes.data))
        for bit, name in EVENTS.items():
            if events & bit:
                self.event_counts[name] += 1
        return events, self._ref.copy()
