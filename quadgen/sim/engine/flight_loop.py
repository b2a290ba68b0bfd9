"""The generated flight loop (generated/c/host/quadgen_flight.c) flying a
:class:`~quadgen.sim.engine.flight.BatchedFlight`.

One call flies a segment of controller steps of every vehicle with the gains held: the reference
rows, the disturbances and the measurement noise of the whole segment go to C as buffers (the
disturbance process draws them in numpy,
:meth:`~quadgen.sim.conditions.disturbance_process.DisturbanceProcess.segment`), the state stays in C for the
segment, and the state, noise, thrust command, aux outputs and saturation share at the end of each
agent step come back as :class:`Records`.  A segment ends where a block of disturbances ends (the
Dryden scales of the next block come from the state there), so a scenario without turbulence flies a
whole episode in one call and an outdoor one two agent steps per call.

What the vehicles fly is what the loop in Python of :meth:`BatchedFlight.agent_step` flies over the
same backend's ``closed_loop_step``, bit for bit: the same lane kernel on the same numbers in the
same order (docs/simulator_speed.md; tests/test_flight_loop_c.py).

Arrays whose addresses the C call reads are bound once and kept referenced here (the state, the
reference table, P, the records of a single agent step); only the gains and the disturbance views
change from call to call.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadgen.model import layout
from quadgen.sim.engine.backend import CBackend, FlightArgs

__all__ = ["CFlightLoop", "Records", "supports"]

_F64 = np.dtype(np.float64)


def supports(backend: Any, plant: Any) -> bool:
    """Whether the C flight loop can fly this controller backend (and plant backend, None: the same):
    the generated host C on both, not a wrapper (a wrapper such as the controller log sees every step)."""
    return type(backend) is CBackend and (plant is None or type(plant) is CBackend)


def _address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


def _per_step(a: np.ndarray, k: int) -> tuple[np.ndarray, int, int]:
    """A per-step input (steps, N, k) as float64 rows with non-negative strides (a copy only where
    needed) and its step and vehicle strides in doubles."""
    s = a.strides
    if a.dtype != _F64 or (k > 1 and s[2] != 8) or s[0] % 8 or s[1] % 8 or s[0] < 0 or s[1] < 0:
        a = np.ascontiguousarray(a, dtype=_F64)
        s = a.strides
    return a, s[0] // 8, s[1] // 8


def _per_vehicle(a: np.ndarray, k: int, n: int) -> tuple[np.ndarray, int]:
    """A per-vehicle input (N, k), or (k,) shared by all, as float64 rows and its vehicle stride in doubles."""
    a = np.asarray(a, dtype=_F64)
    if a.ndim == 1:
        if a.shape != (k,):
            raise ValueError(f"expected {k} values, got shape {a.shape}")
        return np.ascontiguousarray(a), 0
    if a.shape != (n, k):
        raise ValueError(f"expected shape ({n}, {k}), got {a.shape}")
    if (k > 1 and a.strides[1] != 8) or a.strides[0] % 8 or a.strides[0] < 0:
        a = np.ascontiguousarray(a)
    return a, (a.strides[0] // 8 if n > 1 else k)


@dataclass
class Records:
    """What the flight loop records at the end of each agent step: (R, N, k) arrays."""

    x: np.ndarray       # true state (R, N, 12)
    noise: np.ndarray   # measurement noise of the agent step's last controller step (R, N, 12)
    thrust: np.ndarray  # thrust command of that step (R, N, 4)
    aux: np.ndarray     # aux outputs of that step (R, N, layout.N_AUX)
    sat: np.ndarray     # fraction of the agent step's controller steps with a motor at a limit (R, N)

    FIELDS = (("rec_x", "x"), ("rec_noise", "noise"), ("rec_T", "thrust"), ("rec_aux", "aux"), ("rec_sat", "sat"))

    @classmethod
    def empty(cls, count: int, n: int) -> Records:
        return cls(np.empty((count, n, layout.N_STATE)), np.empty((count, n, layout.N_STATE)),
                   np.empty((count, n, layout.N_MOTORS)), np.empty((count, n, layout.N_AUX)), np.empty((count, n)))


class CFlightLoop:
    """The C flight loop of one flight of ``num_envs`` vehicles, ``period`` controller steps per agent step."""

    def __init__(self, backend: CBackend, num_envs: int, period: int) -> None:
        self.backend = backend
        self.n = int(num_envs)
        self.period = int(period)
        self.args = FlightArgs()
        self.args.n = self.n
        self.args.period = self.period
        self._pointer = ctypes.pointer(self.args)
        self._keep: dict[str, Any] = {}          # every array an address in args points into
        self._sat = np.zeros(self.n)             # the saturation count, zero at every agent-step boundary
        self._set("sat", self._sat)
        self.single = Records.empty(1, self.n)   # the records of one agent step, reused
        self._single_addresses = [_address(getattr(self.single, name)) for _, name in Records.FIELDS]
        self._ref_base = self._ref_step = self._ref_rows = 0  # the reference table: address, bytes per row, rows
        self._plant_bound = False
        self._flight_run = backend.flight_run

    def _set(self, field: str, a: np.ndarray) -> None:
        self._keep[field] = a
        setattr(self.args, field, _address(a))

    def _bound(self, field: str, a: Any) -> bool:
        return self._keep.get(field) is a

    def bound_state(self, x: np.ndarray, motors: np.ndarray, ctrl: np.ndarray) -> bool:
        """Whether these very arrays are the bound state (checked when they were bound)."""
        keep = self._keep
        return keep.get("x") is x and keep.get("motors") is motors and keep.get("ctrl_state") is ctrl

    def bind_state(self, x: np.ndarray, motors: np.ndarray, ctrl: np.ndarray) -> None:
        """The true state, motor thrusts and filter states: writeable C-contiguous float64 (N, k),
        updated in place by every call."""
        for field, a, k in (("x", x, layout.N_STATE), ("motors", motors, layout.N_MOTORS),
                            ("ctrl_state", ctrl, layout.N_CTRL)):
            if self._bound(field, a):
                continue
            if a.dtype != _F64 or a.shape != (self.n, k) or not a.flags.c_contiguous or not a.flags.writeable:
                raise ValueError(f"{field} must be a writeable C-contiguous float64 ({self.n}, {k}) array")
            self._set(field, a)

    def bind_vehicles(self, gains: np.ndarray, P: np.ndarray, plant_P: np.ndarray | None,
                      gains_address: int | None = None) -> None:
        """The gains (N, 10) held over the next calls, the controller's P and the plant's (None: the same),
        each (N, k) or (k,) shared.  ``gains_address``: the address of ``gains``, a C-contiguous float64
        (N, 10) array, where the caller knows it (no lookup)."""
        keep = self._keep
        if keep.get("P_source") is not P:
            rows, vs = _per_vehicle(P, layout.N_PARAMS, self.n)
            self._set("P", rows)
            keep["P_source"], self.args.P_vs = P, vs
        if plant_P is None:
            if self._plant_bound:
                keep.pop("plant_P", None)
                keep.pop("plant_P_source", None)
                self.args.plant_P, self.args.plant_P_vs = None, 0
                self._plant_bound = False
        elif keep.get("plant_P_source") is not plant_P or not self._plant_bound:
            rows, vs = _per_vehicle(plant_P, layout.N_PARAMS, self.n)
            self._set("plant_P", rows)
            keep["plant_P_source"], self.args.plant_P_vs = plant_P, vs
            self._plant_bound = True
        if keep.get("gains_source") is gains:
            return
        if gains_address is not None:
            if gains.shape != (self.n, layout.N_GAINS) or gains.dtype != _F64 or not gains.flags.c_contiguous:
                raise ValueError(f"gains must be a C-contiguous float64 ({self.n}, {layout.N_GAINS}) array")
            keep["gains"] = keep["gains_source"] = gains
            self.args.gains, self.args.gains_vs = gains_address, layout.N_GAINS
            return
        rows, vs = _per_vehicle(gains, layout.N_GAINS, self.n)
        self._set("gains", rows)
        keep["gains_source"], self.args.gains_vs = gains, vs

    def bind_reference(self, table: np.ndarray) -> None:
        """The reference table: row k (N_REF,) or (N, N_REF) is the reference of controller step k + 1."""
        if self._keep.get("ref_source") is table:
            return
        rows = np.ascontiguousarray(table, dtype=_F64)
        if rows.ndim == 2 and rows.shape[1] == layout.N_REF:
            ts, vs = rows.strides[0] // 8, 0
        elif rows.ndim == 3 and rows.shape[1:] == (self.n, layout.N_REF):
            ts, vs = rows.strides[0] // 8, layout.N_REF
        else:
            raise ValueError(f"reference table of shape {table.shape} for {self.n} vehicles")
        self._keep["ref_source"], self._keep["ref"] = table, rows
        self._ref_base, self._ref_rows, self._ref_step = _address(rows), rows.shape[0], 8 * ts
        self.args.ref_ts, self.args.ref_vs = ts, vs

    def reference_row(self, k: int) -> tuple[int, int]:
        """Address of row ``k`` of the bound reference table and its vehicle stride in doubles (0: one row
        for every vehicle)."""
        if not 0 <= k < self._ref_rows:
            raise ValueError(f"row {k} outside the reference table of {self._ref_rows} rows")
        return self._ref_base + k * self._ref_step, self.args.ref_vs

    def record_to(self, x: int, thrust: int, sat: int) -> tuple[int, int]:
        """Record the end of the next agent step (a :meth:`run` with ``records=None``) at these addresses of
        packed (N, 12), (N, 4) and (N,) float64 arrays; the noise and aux outputs go to :attr:`single`,
        whose addresses of those two are returned."""
        a = self.args
        a.rec_x, a.rec_T, a.rec_sat = x, thrust, sat
        a.rec_noise, a.rec_aux = self._single_addresses[1], self._single_addresses[3]
        return self._single_addresses[1], self._single_addresses[3]

    def run(self, k: int, d: np.ndarray, noise: np.ndarray, lag: np.ndarray, phase: int, records: Records | None,
            first_record: int) -> None:
        """Fly ``len(d)`` controller steps from controller step ``k`` on (its reference: table row k):
        ``d`` (steps, N, 9) and ``noise`` (steps, N, 12) with any non-negative strides (0: a row shared
        over steps or vehicles), ``lag`` (N, 1); ``phase`` controller steps of the current agent step
        are behind; the agent steps that end in the segment go to ``records`` from row ``first_record`` on
        (None: to the addresses of the last :meth:`record_to`, one agent step at most)."""
        steps = d.shape[0]
        if d.shape != (steps, self.n, layout.N_DIST) or noise.shape != (steps, self.n, layout.N_STATE):
            raise ValueError(f"d {d.shape} and noise {noise.shape} are not ({steps}, {self.n}, 9 / 12)")
        if not (k >= 0 and k + steps <= self._ref_rows and 0 <= phase < self.period):
            raise ValueError(f"steps {k} .. {k + steps} or phase {phase} outside the reference table")
        if (phase + steps) // self.period + first_record > (1 if records is None else records.sat.shape[0]):
            raise ValueError("more agent steps end in this segment than the records hold")
        keep = self._keep
        if keep.get("d_source") is not d:  # else the same view as last time (a constant scenario)
            rows, self.args.d_ts, self.args.d_vs = _per_step(d, layout.N_DIST)
            self._set("d", rows)
            keep["d_source"] = d
        if keep.get("noise_source") is not noise:
            rows, self.args.noise_ts, self.args.noise_vs = _per_step(noise, layout.N_STATE)
            self._set("noise", rows)
            keep["noise_source"] = noise
        if keep.get("lag_source") is not lag:
            rows, self.args.lag_vs = _per_vehicle(lag, 1, self.n)
            self._set("lag", rows)
            keep["lag_source"] = lag
        self.args.ref = self._ref_base + k * self._ref_step
        if records is None:
            pass
        elif records is self.single:
            for (field, _), address in zip(Records.FIELDS, self._single_addresses, strict=True):
                setattr(self.args, field, address)
        else:
            for field, name in Records.FIELDS:
                a = getattr(records, name)
                if not a.flags.c_contiguous or a.dtype != _F64 or a.shape[1] != self.n:
                    raise ValueError(f"records.{name} must be a C-contiguous float64 (R, {self.n}, ...) array")
                self._set(field, a[first_record:] if first_record < a.shape[0] else a)
        self.args.steps = steps
        self.args.phase = phase
        self._flight_run(self._pointer)
