"""Simulator backends: the registry functions batched over N vehicles on float64 (N, k) arrays.

``load_backend(name, params)`` gives one of

- ``"c"`` (default): the generated host C (generated/c/host, double), compiled with the system C
  compiler at first use into the per-user cache (see :mod:`quadgen.codegen.cbuild`) and called once
  per batch through ctypes (bit-identical to CasADi on this machine: same libm, no FMA);
  ``threads`` > 1 uses the OpenMP build, ``exact=False`` glibc's vector sin/cos;
- ``"numpy"``: the generated batched NumPy module (generated/python/quadgen_sim.py);
- ``"casadi"``: the CasADi functions themselves, mapped over N (``Function.map(N, "serial")``): the
  reference the other two are tested against.

The model constants P come from ``params`` at load time.  Inputs are (N, k) float64 arrays (a size-1
input may also be (N,)); the C backend reads rows in place whenever each row is contiguous (C order,
row slices, broadcast rows: no copy) and returns C-contiguous arrays; the NumPy backend returns
Fortran-ordered (N, k) views (C-ordered arrays for batches of up to 16 vehicles, which it evaluates on
Python floats).
"""

from __future__ import annotations

import ctypes
import functools
import json
from abc import ABC, abstractmethod
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from quadgen.codegen import cbuild
from quadgen.codegen.cload import load_library
from quadgen.codegen.pyload import GeneratedCodeMissing, generated_file, load_python
from quadgen.model import build, layout
from quadgen.model.params import Params, load_params

BACKENDS: tuple[str, ...] = ("c", "numpy", "casadi")
_F64 = np.dtype(np.float64)


def _address(a: np.ndarray) -> int:
    """Address of an array's first element."""
    return a.__array_interface__["data"][0]


class BackendError(RuntimeError):
    """A backend cannot be loaded (unknown name, missing generated code, no C compiler)."""


Signature = tuple[tuple[tuple[str, int], ...], tuple[tuple[str, int], ...]]


def _batch(a: Any, k: int, n: int | None, fn: str, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=_F64)
    if name == "ref" and arr.ndim == 2 and arr.shape[1] == layout.N_REF_POSE:
        arr = layout.full_reference(arr)  # the paper's pose reference: feed-forward zero
    if arr.ndim == 1 and k == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2 or arr.shape[1] != k or (n is not None and arr.shape[0] != n):
        want = f"({n if n is not None else 'N'}, {k})"
        raise ValueError(f"{fn}: input {name} must have shape {want}, got {arr.shape}")
    return arr


class Backend(ABC):
    """Batched registry functions with P bound (see the module docstring)."""

    name: str

    def __init__(self, params: Params, signatures: dict[str, Signature]) -> None:
        self.params = params
        self.P = params.to_vector()
        self.signatures = signatures

    @abstractmethod
    def _call(self, fn: str, args: list[np.ndarray], n: int) -> tuple[np.ndarray, ...]:
        """Evaluate ``fn`` on validated (n, k) inputs (P excluded); one (n, k) array per output."""

    def call(self, fn: str, *args: Any) -> tuple[np.ndarray, ...]:
        """Evaluate registry function ``fn`` on N vehicles (P is bound); one array per output."""
        try:
            ins, _ = self.signatures[fn]
        except KeyError:
            raise KeyError(f"unknown function {fn!r}; known: {', '.join(self.signatures)}") from None
        batch_ins = [(name, k) for name, k in ins if name != "P"]
        if len(args) != len(batch_ins):
            raise TypeError(f"{fn} takes {len(batch_ins)} arrays ({', '.join(n for n, _ in batch_ins)})")
        n = np.shape(args[0])[0] if np.ndim(args[0]) else None
        arrays = [_batch(a, k, n, fn, name) for a, (name, k) in zip(args, batch_ins, strict=True)]
        return self._call(fn, arrays, arrays[0].shape[0])

    def prepared(self, fn: str, n: int) -> Callable[..., tuple[np.ndarray, ...]]:
        """``fn`` for batches of ``n`` vehicles, called like :meth:`call` with the same results (the C
        backend binds buffers once, see :class:`PreparedCall`; here simply :meth:`call`)."""
        return functools.partial(self.call, fn)

    def closed_loop_step(
        self, x: Any, motors: Any, ctrl: Any, ref: Any, gains: Any, d: Any, noise: Any, lag: Any
    ) -> tuple[np.ndarray, ...]:
        """(x_next, motors_next, ctrl_state_next, T_cmd, aux): one controller period of N vehicles."""
        return self.call("closed_loop_step", x, motors, ctrl, ref, gains, d, noise, lag)

    def controller_step(self, ctrl: Any, x_meas: Any, ref: Any, gains: Any) -> tuple[np.ndarray, ...]:
        """(ctrl_state_next, T, aux) of one controller step."""
        return self.call("controller_step", ctrl, x_meas, ref, gains)

    def motor_step(self, motors: Any, T_cmd: Any, lag: Any) -> np.ndarray:
        """Eq (M3), the motor law: the thrusts (N, 4) one period later, ``lag`` (N, 1) of eq (M2)."""
        return self.call("motor_step", motors, T_cmd, lag)[0]

    def plant_step(self, x: Any, thrusts: Any, d: Any) -> np.ndarray:
        """x_next after one controller period of RK4 with the thrusts held."""
        return self.call("plant_step", x, thrusts, d)[0]

    def gain_law(self, k0: Any, n: Any, a: Any) -> np.ndarray:
        """Eq (22): the five tuned gains k = k0 (1 + a clip(n))."""
        return self.call("gain_law", k0, n, a)[0]

    def reward(self, err_norm: Any) -> np.ndarray:
        """Eq (26) reward of each attitude-error norm, (N, 1)."""
        return self.call("reward", err_norm)[0]


class CasadiBackend(Backend):
    """The CasADi registry functions mapped over N (the reference)."""

    name = "casadi"

    def __init__(self, params: Params) -> None:
        self._reg = build(params, parametric=True)
        sigs = {
            k: (
                tuple((f.name_in(i), f.nnz_in(i)) for i in range(f.n_in())),
                tuple((f.name_out(i), f.nnz_out(i)) for i in range(f.n_out())),
            )
            for k, f in self._reg.items()
        }
        super().__init__(params, sigs)
        self._maps: dict[tuple[str, int], Any] = {}

    def mapped(self, fn: str, n: int) -> Any:
        """``Function.map(n, "serial")`` of registry function ``fn`` (cached)."""
        key = (fn, n)
        if key not in self._maps:
            self._maps[key] = self._reg[fn].map(n, "serial")
        return self._maps[key]

    def _call(self, fn: str, args: list[np.ndarray], n: int) -> tuple[np.ndarray, ...]:
        f = self._reg[fn]
        dm = [a.T for a in args]
        if f.n_in() > len(args):
            dm.append(self.P)
        res = self.mapped(fn, n).call(dm)
        return tuple(np.ascontiguousarray(r.full().T) for r in res)


@lru_cache(maxsize=4)
def _load_module(path: Path) -> ModuleType:
    try:
        return load_python(path)
    except ImportError as exc:  # pragma: no cover - a .py path always has a loader
        raise BackendError(str(exc)) from exc


class NumpyBackend(Backend):
    """The generated batched NumPy module."""

    name = "numpy"

    def __init__(self, params: Params) -> None:
        path = _generated("python/quadgen_sim.py")
        self.module = _load_module(path)
        super().__init__(params, dict(self.module.SIGNATURES))
        self._fns: dict[str, Callable[..., Any]] = {k: getattr(self.module, k) for k in self.signatures}

    def _call(self, fn: str, args: list[np.ndarray], n: int) -> tuple[np.ndarray, ...]:
        ins, outs = self.signatures[fn]
        extra = [self.P] if any(name == "P" for name, _ in ins) else []
        res = self._fns[fn](*args, *extra)
        return (res,) if len(outs) == 1 else tuple(res)


def _generated(rel: str) -> Path:
    try:
        return generated_file(rel)
    except GeneratedCodeMissing as exc:
        raise BackendError(str(exc)) from exc


def host_library(openmp: bool = False, exact: bool = True) -> Path:
    """Build (or find in the cache) the host C shared library (see :func:`cbuild.host_options`): the
    flight loop (generated/c/host/quadgen_flight.c) and, in the same translation unit, every registry
    function of quadgen_host.c."""
    src = _generated("c/host/quadgen_flight.c")
    host = _generated("c/host/quadgen_host.c")
    try:
        flags, libs = cbuild.host_options(openmp, exact)
        name = "quadgen_host" + ("_omp" if openmp else "") + ("" if exact else "_mvec")
        headers = [host, host.with_name("quadgen_host.h"), src.with_name("quadgen_flight.h")]
        return cbuild.build_shared(name, [src], headers, flags, libs)
    except cbuild.CompilerNotFoundError as exc:
        raise BackendError(f"backend 'c' needs a C compiler: {exc}") from None
    except cbuild.BuildError as exc:
        raise BackendError(str(exc)) from None


class FlightArgs(ctypes.Structure):
    """The arguments of one call of the generated flight loop: ``quadgen_flight_args`` of
    generated/c/host/quadgen_flight.h, field for field (strides in doubles, addresses as integers)."""

    _fields_ = [(name, ctypes.c_int64) for name in ("n", "steps", "period", "phase")] + [
        (name, ctypes.c_void_p) for name in ("x", "motors", "ctrl_state", "sat", "gains")] + [
        ("gains_vs", ctypes.c_int64), ("ref", ctypes.c_void_p), ("ref_ts", ctypes.c_int64), ("ref_vs", ctypes.c_int64),
        ("d", ctypes.c_void_p), ("d_ts", ctypes.c_int64), ("d_vs", ctypes.c_int64),
        ("noise", ctypes.c_void_p), ("noise_ts", ctypes.c_int64), ("noise_vs", ctypes.c_int64),
        ("lag", ctypes.c_void_p), ("lag_vs", ctypes.c_int64), ("P", ctypes.c_void_p), ("P_vs", ctypes.c_int64),
        ("plant_P", ctypes.c_void_p), ("plant_P_vs", ctypes.c_int64)] + [
        (name, ctypes.c_void_p) for name in ("rec_x", "rec_noise", "rec_T", "rec_aux", "rec_sat")]


class PreparedCall:
    """A registry function of the C backend for batches of ``n`` vehicles with its buffers bound once:
    a call copies the inputs into them (validated as :meth:`Backend.call` does), makes one ctypes call
    on addresses computed at construction and returns copies of the outputs, so the results are those
    of :meth:`Backend.call` at a fraction of its per-call cost (the agent step's observation).  Its
    buffers are its own: one per caller (a flight), not shared between threads."""

    def __init__(self, backend: CBackend, fn: str, n: int) -> None:
        ins, outs = backend.signatures[fn]
        self.backend, self.fn, self.n = backend, fn, int(n)
        self._inputs = [(name, k) for name, k in ins if name != "P"]
        self._buffers = [np.zeros((self.n, k)) for _, k in self._inputs]
        self._outputs = [np.empty((self.n, k)) for _, k in outs]
        self._uses_P = len(self._inputs) < len(ins)
        self._P: np.ndarray | None = None
        self._bind()

    def _bind(self) -> None:
        ins, _ = self.backend.signatures[self.fn]
        it = iter(self._buffers)
        addresses, strides = [], []
        for name, k in ins:
            a = next(it) if name != "P" else np.ascontiguousarray(self.backend.P, dtype=_F64)
            if name == "P":
                if a.ndim == 2 and a.shape[0] != self.n:
                    raise ValueError(f"{self.fn}: P has {a.shape[0]} rows for a batch of {self.n} vehicles")
                self._P = self.backend.P
                self._P_rows = a
            strides.append(0 if a.ndim == 1 else k)
            addresses.append(_address(a))
        self._strides = np.array(strides, dtype=np.intc)
        self._call = functools.partial(self.backend._fns[self.fn], self.n, *addresses, _address(self._strides),
                                       *(_address(o) for o in self._outputs))

    def __call__(self, *args: Any) -> tuple[np.ndarray, ...]:
        if len(args) != len(self._inputs):
            raise TypeError(f"{self.fn} takes {len(self._inputs)} arrays")
        for buf, a, (name, k) in zip(self._buffers, args, self._inputs, strict=True):
            np.copyto(buf, _batch(a, k, self.n, self.fn, name))
        if self._uses_P and self.backend.P is not self._P:
            self._bind()
        self._call()
        return tuple(o.copy() for o in self._outputs)


class CBackend(Backend):
    """The generated host C (double), one ctypes call per batch; :meth:`flight_run` flies many
    controller steps in one call (the generated flight loop, :mod:`quadgen.sim.engine.flight_loop`)."""

    name = "c"

    def __init__(self, params: Params, threads: int = 1, exact: bool = True) -> None:
        manifest = json.loads(_generated("manifest.json").read_text())
        sigs = {
            f["name"]: (
                tuple((p["name"], p["size"]) for p in f["inputs"]),
                tuple((p["name"], p["size"]) for p in f["outputs"]),
            )
            for f in manifest["functions"]
        }
        super().__init__(params, sigs)
        openmp = threads > 1
        if openmp and not cbuild.openmp_available(cbuild.find_compiler()):
            raise BackendError("threads > 1 needs a C compiler with OpenMP (-fopenmp); use threads=1")
        self.library_path = host_library(openmp, exact)
        self.exact = exact
        self._lib = load_library(self.library_path)
        self.threads = threads
        if openmp:
            self._lib.quadgen_host_set_threads(ctypes.c_int(threads))
        self._flight = self._lib.quadgen_flight_run
        self._flight.argtypes, self._flight.restype = [ctypes.POINTER(FlightArgs)], None
        size = self._lib.quadgen_flight_args_size
        size.argtypes, size.restype = [], ctypes.c_int64
        if size() != ctypes.sizeof(FlightArgs):
            raise BackendError(f"{self.library_path}: quadgen_flight_args has {size()} bytes, FlightArgs "
                               f"{ctypes.sizeof(FlightArgs)}: regenerate (make codegen)")
        self._fns: dict[str, Any] = {}
        for fn, (ins, outs) in sigs.items():
            cfn = getattr(self._lib, f"quadgen_host_{fn}_batch")
            cfn.restype = None
            cfn.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * (len(ins) + 1 + len(outs))
            self._fns[fn] = cfn

    def _call(self, fn: str, args: list[np.ndarray], n: int) -> tuple[np.ndarray, ...]:
        ins, outs = self.signatures[fn]
        keep: list[np.ndarray] = []   # every array whose address is passed stays referenced here
        strides: list[int] = []
        it = iter(args)
        for name, k in ins:
            a = self.P if name == "P" else next(it)
            if a.ndim == 1:           # P shared by every vehicle
                strides.append(0)
            else:
                # Rows must be contiguous doubles; any non-negative row stride is passed as is (a
                # C-contiguous array, a row slice, a broadcast row with stride 0): no copy.
                if (k > 1 and a.strides[1] != 8) or a.strides[0] % 8 or a.strides[0] < 0:
                    a = np.ascontiguousarray(a)
                strides.append(a.strides[0] // 8 if a.shape[0] > 1 else k)
            keep.append(a)
        stride_arr = np.array(strides, dtype=np.intc)
        results = tuple(np.empty((n, k)) for _, k in outs)
        # __array_interface__ gives the data address without building a ctypes object per array
        # (the per-call overhead that dominates a single-vehicle flight).
        self._fns[fn](
            n, *(_address(a) for a in keep), _address(stride_arr), *(_address(r) for r in results)
        )
        return results


    def prepared(self, fn: str, n: int) -> Callable[..., tuple[np.ndarray, ...]]:
        """A :class:`PreparedCall` of ``fn`` for batches of ``n`` vehicles."""
        if fn not in self.signatures:
            raise KeyError(f"unknown function {fn!r}; known: {', '.join(self.signatures)}")
        return PreparedCall(self, fn, n)

    def flight_run(self, args: Any) -> None:
        """One call of the generated flight loop: ``args`` a :class:`FlightArgs` (or a ctypes pointer to
        one) whose every address points into arrays the caller keeps alive and in the shapes it states."""
        self._flight(args)


def load_backend(name: str = "c", params: Params | None = None, threads: int = 1, exact: bool = True) -> Backend:
    """The backend called ``name`` (one of BACKENDS) with P from ``params`` (default parameters).

    For ``"c"``: ``threads`` > 1 runs batches on that many OpenMP threads; ``exact=False`` uses the
    vector sin/cos of glibc's libmvec in the batch kernels (within 3 ulp: results then agree with
    CasADi to rounding times the conditioning instead of bit for bit; about 1.5x faster)."""
    params = params if params is not None else load_params()
    if name == "c":
        return CBackend(params, threads=threads, exact=exact)
    if name == "numpy":
        return NumpyBackend(params)
    if name == "casadi":
        return CasadiBackend(params)
    raise BackendError(f"unknown simulator backend {name!r}; valid names: {', '.join(BACKENDS)}")
