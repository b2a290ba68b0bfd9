"""The agent's side of an agent step on the C backend: the gain law in, what the agent sees out.

A training vector step is one call of the generated flight loop (about 70 µs for 16 vehicles x 20
controller steps) and, around it, what the agent gives and gets: the full gain vector of its action
(eq 22, the registry's ``gains_from_action``) and, at the end of the step, the observation, the
attitude errors, the eq (26) reward and the checks of the environment.  :class:`AgentView` makes
each of these one ctypes call of the generated C (generated/c/host/quadgen_flight.c,
``quadgen_flight_observe``: the registry's ``observation_<kind>``, ``wrap_angle`` and ``reward``
batch functions, the same that :meth:`quadgen.sim.engine.flight.BatchedFlight._result` calls one by one, so
the results are bit for bit theirs).

The outputs are fresh arrays for every agent step (a caller may keep them), cut from blocks that
are allocated for many steps at once (:class:`Blocks`): a ctypes call needs each array's address,
and asking numpy for it costs about a microsecond an array, more than the rest of the Python of a
step.  A block's row is never handed out twice; the block is freed when no result refers to it.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from typing import Any

import numpy as np

from quadgen.codegen.cload import load_library
from quadgen.model import layout

__all__ = ["AgentView", "Blocks", "ViewArgs"]

_F64 = np.dtype(np.float64)
#: Bytes of the rows a block holds (a block: at least one row).
_BLOCK_BYTES = 1 << 18


def _address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


class ViewArgs(ctypes.Structure):
    """``quadgen_flight_view_args`` of generated/c/host/quadgen_flight.h, field for field (strides in
    doubles, addresses as integers)."""

    _fields_ = [("n", ctypes.c_int64), ("rows", ctypes.c_int64), ("kind", ctypes.c_int64),
                ("first", ctypes.c_double)] + [
        item for name in ("x", "noise_meas", "noise_last", "ref", "aux")
        for item in ((name, ctypes.c_void_p), (f"{name}_ts", ctypes.c_int64), (f"{name}_vs", ctypes.c_int64))] + [
        (name, ctypes.c_void_p) for name in ("obs", "e_eta", "err_norm", "reward", "obs_f32", "diverged", "ref_out")]


@lru_cache(maxsize=8)
def _library(path: str) -> tuple[Any, dict[str, int]]:
    """The host library's view and gain-law entry points, and its observation kinds by name."""
    void_p = ctypes.c_void_p
    lib = load_library(path, {
        "quadgen_flight_observe": ([ctypes.POINTER(ViewArgs)], None),
        "quadgen_flight_view_args_size": ([], ctypes.c_int64),
        "quadgen_flight_observation_name": ([ctypes.c_int64], ctypes.c_char_p),
        "quadgen_host_gains_from_action_batch": ([ctypes.c_int] + [void_p] * 6, None),
    })
    if lib.quadgen_flight_view_args_size() != ctypes.sizeof(ViewArgs):
        raise RuntimeError(f"{path}: quadgen_flight_view_args has {lib.quadgen_flight_view_args_size()} bytes, "
                           f"ViewArgs {ctypes.sizeof(ViewArgs)}: regenerate (make codegen)")
    kinds: dict[str, int] = {}
    while (name := lib.quadgen_flight_observation_name(len(kinds))) is not None:
        kinds[name.decode()] = len(kinds)
    return lib, kinds


class Blocks:
    """Fresh output arrays, one set per call, cut from blocks allocated for many calls at once.

    ``fields``: (shape, dtype) of each array of a set.  :meth:`take` returns the next set (views, row
    i of each block) and their addresses, computed once per block."""

    def __init__(self, fields: list[tuple[tuple[int, ...], Any]]) -> None:
        self._fields = [(tuple(shape), np.dtype(dtype)) for shape, dtype in fields]
        row_bytes = sum(int(np.prod(shape, dtype=np.int64)) * dt.itemsize for shape, dt in self._fields)
        self._rows = max(1, _BLOCK_BYTES // max(row_bytes, 1))
        self._next = self._rows
        self._sets: list[tuple[np.ndarray, ...]] = []  # row i of every block
        self._addresses: list[tuple[int, ...]] = []    # and their addresses

    def take(self) -> tuple[tuple[np.ndarray, ...], tuple[int, ...]]:
        """The next set of arrays (never handed out before) and their addresses."""
        i = self._next
        if i == self._rows:  # a new block of every field, its rows cut at once
            blocks = [np.empty((self._rows, *shape), dtype=dt) for shape, dt in self._fields]
            self._sets = list(zip(*(list(b) for b in blocks), strict=True))
            self._addresses = list(zip(*(range(_address(b), _address(b) + b.nbytes, b.strides[0]) for b in blocks),
                                       strict=True))
            i = 0
        self._next = i + 1
        return self._sets[i], self._addresses[i]


def _strides(a: np.ndarray, k: int) -> tuple[np.ndarray, int, int]:
    """``a`` (rows, N, k) or (N, k) as float64 rows of k contiguous doubles (a copy only where needed)
    and its row and vehicle strides in doubles (0 for a row shared by every vehicle)."""
    if a.dtype != _F64 or a.strides[-1] != 8 or any(s < 0 or s % 8 for s in a.strides):
        a = np.ascontiguousarray(a, dtype=_F64)
    if a.shape[-1] != k:
        raise ValueError(f"expected rows of {k} values, got shape {a.shape}")
    s = [st // 8 for st in a.strides]
    return (a, s[0], s[1]) if a.ndim == 3 else (a, 0, s[0])


#: The arrays of one agent step, in the order :meth:`AgentView.step_outputs` returns them (the fields of
#: :class:`quadgen.sim.engine.flight.AgentStepResult`): the view's outputs and the records the flight loop writes.
STEP_FIELDS: tuple[str, ...] = ("obs", "e_eta", "err_norm", "x", "ref", "saturated", "thrust", "reward", "obs_f32",
                                "diverged")


class AgentView:
    """The gain law and the end-of-step view of one flight of ``n`` vehicles on a C backend."""

    def __init__(self, backend: Any, n: int) -> None:
        lib, self.kinds = _library(str(backend.library_path))
        self.n = n = int(n)
        self._observe = lib.quadgen_flight_observe
        self._gain_law = lib.quadgen_host_gains_from_action_batch
        self.args = ViewArgs()
        self.args.n = n
        self._pointer = ctypes.pointer(self.args)
        self._keep: dict[str, Any] = {}
        self._step_fixed: tuple[int, int, int, int] | None = None
        # The gain law: the action copied into a bound buffer; manual gains and a bound when they change.
        self._action = np.zeros((n, layout.N_TUNED))
        self._fallback = np.empty((n, 1))  # the second output of gains_from_action: not used here
        self._fallback_address = _address(self._fallback)
        self._gain_strides = np.array([0, layout.N_TUNED, 1], dtype=np.intc)
        self._gain_sources: tuple[Any, Any] = (None, None)
        self._gain_addresses = (0, _address(self._action), 0, _address(self._gain_strides))
        self._gain_blocks = Blocks([((n, layout.N_GAINS), _F64)])
        #: The last gains the gain law returned and their address (the flight binds them without asking numpy).
        self.last_gains: tuple[np.ndarray | None, int] = (None, 0)
        shapes = {"obs": ((n, layout.N_OBS), _F64), "e_eta": ((n, 3), _F64), "err_norm": ((n,), _F64),
                  "x": ((n, layout.N_STATE), _F64), "ref": ((n, layout.N_REF), _F64), "saturated": ((n,), _F64),
                  "thrust": ((n, layout.N_MOTORS), _F64), "reward": ((n,), _F64),
                  "obs_f32": ((n, layout.N_OBS), np.float32), "diverged": ((n,), np.bool_)}
        self._step_blocks = Blocks([shapes[name] for name in STEP_FIELDS])

    def kind(self, observation: str) -> int:
        """Index of an observation kind in the generated code."""
        try:
            return self.kinds[observation]
        except KeyError:
            raise ValueError(f"observation {observation!r} is not in the generated code "
                             f"({', '.join(self.kinds)}): regenerate (make codegen)") from None

    # ------------------------------------------------------------------ in: the gain law
    def gains(self, manual: np.ndarray, action: np.ndarray, a: np.ndarray, clip: bool = False) -> np.ndarray:
        """Eq (22) through the generated ``gains_from_action`` batch function: ``manual`` (N_GAINS,) for
        every vehicle, ``action`` (n, N_TUNED) float64 (``clip``: clipped to [-1, 1] first, as
        ``numpy.clip`` does: NaN stays NaN), ``a`` (n, 1); a fresh (n, N_GAINS) array."""
        if self._gain_sources[0] is not manual or self._gain_sources[1] is not a:
            m = np.ascontiguousarray(manual, dtype=_F64)
            av = np.ascontiguousarray(a, dtype=_F64)
            if m.shape != (layout.N_GAINS,) or av.shape != (self.n, 1):
                raise ValueError(f"manual gains {m.shape} and a {av.shape}: expected ({layout.N_GAINS},) and "
                                 f"({self.n}, 1)")
            self._keep["manual"], self._keep["a"] = m, av
            self._gain_sources = (manual, a)
            self._gain_addresses = (_address(m), self._gain_addresses[1], _address(av), self._gain_addresses[3])
        if clip:  # numpy.clip's min(max(x, lo), hi), NaN propagated, into the bound buffer
            np.minimum(np.maximum(action, -1.0, out=self._action), 1.0, out=self._action)
        else:
            np.copyto(self._action, action)
        (out,), (address,) = self._gain_blocks.take()
        manual_p, action_p, a_p, strides_p = self._gain_addresses
        self._gain_law(self.n, manual_p, action_p, a_p, strides_p, address, self._fallback_address)
        self.last_gains = (out, address)
        return out

    # ------------------------------------------------------------------ out: what the agent sees
    def step_outputs(self) -> tuple[tuple[np.ndarray, ...], tuple[int, ...]]:
        """Fresh arrays (and their addresses) of one agent step, in :data:`STEP_FIELDS` order: the view's
        outputs and the records the flight loop writes (``x``, ``saturated``, ``thrust``)."""
        return self._step_blocks.take()

    def observe_step(self, kind: int, x: int, noise_meas: np.ndarray, noise_last: int, ref: int, ref_vs: int,
                     aux: int, out: tuple[int, ...]) -> None:
        """One agent step: ``x``, ``noise_last`` and ``aux`` addresses of packed (n, k) rows, ``noise_meas``
        (n, 12) the observation's noise, ``ref`` the address of the reference row(s) (``ref_vs`` 0: one row
        for all), ``out`` the addresses of :meth:`step_outputs`."""
        args = self.args
        if self._keep.get("noise_meas_source") is not noise_meas:  # a constant scenario's: the same view
            rows, _, vs = _strides(noise_meas, layout.N_STATE)
            self._keep["noise_meas_source"], self._keep["noise_meas"] = noise_meas, rows
            args.noise_meas, args.noise_meas_vs = _address(rows), vs
        fixed = (kind, noise_last, aux, ref_vs)
        if self._step_fixed != fixed:  # what stays the same from step to step of a flight
            args.rows, args.kind, args.first, args.x_vs = 1, kind, 0.0, layout.N_STATE
            args.noise_last, args.noise_last_vs, args.aux, args.aux_vs = noise_last, layout.N_STATE, aux, layout.N_AUX
            args.x_ts = args.noise_meas_ts = args.noise_last_ts = args.ref_ts = args.aux_ts = 0
            args.ref_vs = ref_vs
            self._step_fixed = fixed
        args.x, args.ref = x, ref
        args.obs, args.e_eta, args.err_norm, args.ref_out = out[0], out[1], out[2], out[4]
        args.reward, args.obs_f32, args.diverged = out[7], out[8], out[9]
        self._observe(self._pointer)

    def observe(self, kind: int, first: float, x: np.ndarray, noise_meas: np.ndarray, noise_last: np.ndarray,
                ref: np.ndarray, aux: np.ndarray) -> dict[str, np.ndarray]:
        """Any number of agent steps at once: ``x``, ``noise_meas``, ``noise_last`` (rows, n, 12) or (n, 12),
        ``aux`` (rows, n, N_AUX) or (n, N_AUX), ``ref`` (rows, [n,] N_REF) or ([n,] N_REF) (one row shared
        by every vehicle without the n); fresh arrays by :data:`STEP_FIELDS` name (the view's outputs)."""
        rows = x.shape[0] if x.ndim == 3 else 1
        lead = (rows, self.n) if x.ndim == 3 else (self.n,)
        args = self.args
        self._keep.pop("noise_meas_source", None)  # observe_step binds its noise and fixed fields again
        self._step_fixed = None
        keep = []
        for name, a, k in (("x", x, layout.N_STATE), ("noise_meas", noise_meas, layout.N_STATE),
                           ("noise_last", noise_last, layout.N_STATE), ("aux", aux, layout.N_AUX)):
            if a.shape != (*lead, k):
                raise ValueError(f"{name} has shape {a.shape}, expected {(*lead, k)}")
            rows_a, ts, vs = _strides(a, k)
            keep.append(rows_a)
            setattr(args, name, _address(rows_a))
            setattr(args, f"{name}_ts", ts)
            setattr(args, f"{name}_vs", vs)
        shared = ref.ndim == (2 if x.ndim == 3 else 1)
        if ref.shape != ((rows,) if x.ndim == 3 else ()) + (() if shared else (self.n,)) + (layout.N_REF,):
            raise ValueError(f"ref has shape {ref.shape} for {lead} vehicle rows")
        ref_rows = ref if ref.dtype == _F64 and ref.strides[-1] == 8 and min(ref.strides) >= 0 else \
            np.ascontiguousarray(ref, dtype=_F64)
        keep.append(ref_rows)
        s = [st // 8 for st in ref_rows.strides]
        args.ref = _address(ref_rows)
        args.ref_ts = s[0] if x.ndim == 3 else 0
        args.ref_vs = 0 if shared else s[-2]
        out = {"obs": np.empty((*lead, layout.N_OBS)), "e_eta": np.empty((*lead, 3)), "err_norm": np.empty(lead),
               "reward": np.empty(lead), "obs_f32": np.empty((*lead, layout.N_OBS), dtype=np.float32),
               "diverged": np.empty(lead, dtype=np.bool_), "ref": np.empty((*lead, layout.N_REF))}
        args.obs, args.e_eta, args.err_norm, args.reward, args.obs_f32, args.diverged, args.ref_out = (
            _address(out[k]) for k in ("obs", "e_eta", "err_norm", "reward", "obs_f32", "diverged", "ref"))
        args.rows, args.kind, args.first = rows, kind, float(first)
        self._observe(self._pointer)
        return out
