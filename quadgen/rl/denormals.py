"""Flush subnormal floats to zero while training, on the calling thread and on torch's intra-op threads.

After a few thousand updates some weights, gradients or Adam moments of the networks become subnormal,
and every operation on them takes the CPU's slow path: measured here, one TD3 update on a 10-minute
checkpoint took 93 ms instead of 10 ms.  Values below 1.2e-38 change nothing else.

``torch.set_flush_denormal`` sets the flag (x86's MXCSR FTZ and DAZ bits) of the calling thread only.
With ``torch_threads`` > 1 the matrix products also run on the worker threads of torch's OpenMP pool,
which keep the flag they were created with: measured here (docs/training_speed.md, "Two cores"), the
default config with two torch threads made 87.6-89.5 updates/s with the flag on the main thread alone,
against 152.8-156.2 with one thread (bench/results/train_speed_threads.json), and 260-272 with it on
both (bench/results/train_speed.json).  :func:`flush_denormals` therefore also runs a
parallel region of torch's own OpenMP runtime (libgomp's ``GOMP_parallel``, the entry point that
``#pragma omp parallel`` compiles to) in which every thread of the team sets the flag; its team is the
pool that torch's kernels use when called from this thread, which :func:`pool_flushes` confirms.  Where
torch is not built with libgomp the pool is left as it is (slower with subnormals, never wrong).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
from collections.abc import Iterator
from pathlib import Path

_REGION = ctypes.CFUNCTYPE(None, ctypes.c_void_p)


def _load(path: Path) -> ctypes.CDLL | None:
    try:
        lib = ctypes.CDLL(str(path))
        lib.GOMP_parallel.argtypes = [_REGION, ctypes.c_void_p, ctypes.c_uint, ctypes.c_uint]
        lib.GOMP_parallel.restype = None
        return lib
    except (OSError, AttributeError):
        return None


@functools.cache
def _candidates() -> tuple[ctypes.CDLL, ...]:
    """The GNU OpenMP runtimes torch's kernels may use: those mapped into this process (torch loaded its
    own; a C extension built with -fopenmp may have brought the system's), then the copy in torch's lib
    folder.  Which one torch's pool belongs to is found by trying (:func:`set_flush_denormal`)."""
    import torch

    if "OpenMP" not in torch.__config__.parallel_info():
        return ()
    paths: list[Path] = []
    try:
        with open("/proc/self/maps") as maps:
            paths += sorted({Path(line.split()[-1]) for line in maps if "libgomp" in line.rsplit("/", 1)[-1]})
    except OSError:
        pass
    paths += sorted((Path(torch.__file__).parent / "lib").glob("libgomp*.so*"))
    seen: set[Path] = set()
    libs = []
    for path in paths:
        real = path.resolve()
        if real not in seen and (lib := _load(real)) is not None:
            seen.add(real)
            libs.append(lib)
    return tuple(libs)


_pool_runtime: list[ctypes.CDLL] = []  # the runtime whose parallel region reached torch's pool


def _libgomp() -> ctypes.CDLL | None:
    """The runtime found to hold torch's pool, else the first candidate (None: no libgomp)."""
    if _pool_runtime:
        return _pool_runtime[0]
    found = _candidates()
    return found[0] if found else None


def _region(lib: ctypes.CDLL, enabled: bool, threads: int) -> None:
    import torch

    def region(_: int | None) -> None:  # runs on each thread of the team, the calling one included
        torch.set_flush_denormal(enabled)

    lib.GOMP_parallel(_REGION(region), None, threads, 0)


def set_flush_denormal(enabled: bool) -> bool:
    """Set the flag on this thread and on every thread of torch's intra-op pool (``torch.get_num_threads()``).

    Returns False when the pool's threads could not be reached (no libgomp, or none whose parallel
    region reached torch's pool, as :func:`pool_flushes` checks); this thread is set anyway."""
    import torch

    torch.set_flush_denormal(enabled)
    threads = torch.get_num_threads()
    if threads == 1:
        return True
    if enabled:  # the probe can tell only here which runtime reached the pool: the flag must show on it
        for lib in _pool_runtime or _candidates():
            _region(lib, True, threads)
            if pool_flushes():
                _pool_runtime[:] = [lib]
                return True
        return False
    libs = _pool_runtime or _candidates()
    for lib in libs:
        _region(lib, False, threads)
    return bool(libs) and not pool_flushes()


def pool_flushes() -> bool:
    """True when every torch thread treats a subnormal input as zero: a multiply large enough for
    torch to split it over its threads turns a subnormal (written as its bit pattern, 2^-127) into 0 in
    every part."""
    import torch

    n = 64 * 1024 * max(1, torch.get_num_threads())
    x = torch.full((n,), 0x00400000, dtype=torch.int32).view(torch.float32)
    return bool((x * 1.0 == 0).all())


@contextlib.contextmanager
def flush_denormals() -> Iterator[None]:
    """Flush subnormals to zero inside the block on this thread and torch's pool; torch's default (off)
    is restored after it."""
    set_flush_denormal(True)
    try:
        yield
    finally:
        set_flush_denormal(False)
