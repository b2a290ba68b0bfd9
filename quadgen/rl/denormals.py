"""Flush subnormal floats to zero while training, on the calling thread and on torch's intra-op threads.

After a few thousand updates some weights, gradients or Adam moments of the networks become subnormal,
and every operation on them takes the CPU's slow path: measured here, one TD3 update on a 10-minute
checkpoint took 93 ms instead of 10 ms.  Values below 1.2e-38 change nothing else.

``torch.set_flush_denormal`` sets the flag (x86's MXCSR FTZ and DAZ bits) of the calling thread only.
With ``torch_threads`` > 1 the matrix products also run on the worker threads of torch's OpenMP pool,
which keep the flag they were created with: measured here (docs/training_speed.md, "Two cores"), the
default config with two torch threads made 138-141 updates/s with the flag on the main thread alone,
fewer than with one thread, and 265-276 with it on both.  :func:`flush_denormals` therefore also runs a
parallel region of torch's own OpenMP runtime (libgomp's ``GOMP_parallel``, the entry point that
``#pragma omp parallel`` compiles to) in which every thread of the team sets the flag; its team is the
pool that torch's kernels use when called from this thread.  Where torch is not built with libgomp the
pool is left as it is (slower with subnormals, never wrong), and :func:`pool_flushes` reports it.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
from collections.abc import Iterator
from pathlib import Path

import torch

_REGION = ctypes.CFUNCTYPE(None, ctypes.c_void_p)


@functools.cache
def _libgomp() -> ctypes.CDLL | None:
    """Torch's OpenMP runtime when it is GNU libgomp: the copy in torch's lib folder, else the one mapped
    into this process (it is already loaded, so this is the same instance torch's kernels use)."""
    if "OpenMP" not in torch.__config__.parallel_info():
        return None
    candidates = sorted((Path(torch.__file__).parent / "lib").glob("libgomp*.so*"))
    if not candidates:
        try:
            with open("/proc/self/maps") as maps:
                candidates = sorted({Path(line.split()[-1]) for line in maps
                                     if "libgomp" in line.rsplit("/", 1)[-1]})
        except OSError:
            return None
    for path in candidates:
        try:
            lib = ctypes.CDLL(str(path))
            lib.GOMP_parallel.argtypes = [_REGION, ctypes.c_void_p, ctypes.c_uint, ctypes.c_uint]
            lib.GOMP_parallel.restype = None
            return lib
        except (OSError, AttributeError):
            continue
    return None


def set_flush_denormal(enabled: bool) -> bool:
    """Set the flag on this thread and on every thread of torch's intra-op pool (``torch.get_num_threads()``).

    Returns False when the pool's threads could not be reached (not libgomp); this thread is set anyway."""
    torch.set_flush_denormal(enabled)
    threads = torch.get_num_threads()
    if threads == 1:
        return True
    lib = _libgomp()
    if lib is None:
        return False

    def region(_: int | None) -> None:  # runs on each thread of the team, the calling one included
        torch.set_flush_denormal(enabled)

    lib.GOMP_parallel(_REGION(region), None, threads, 0)
    return True


def pool_flushes() -> bool:
    """True when every torch thread treats a subnormal input as zero: a multiply large enough for
    torch to split it over its threads turns a subnormal (written as its bit pattern, 2^-127) into 0 in
    every part."""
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
