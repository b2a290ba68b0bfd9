"""Subnormal flushing on every thread of torch's intra-op pool (quadgen/rl/denormals.py): without it the
pool's worker threads ran the default config's matrix products on the slow path (docs/training_speed.md)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch

from quadgen.rl import denormals


@pytest.fixture()
def two_threads() -> Iterator[None]:
    if denormals._libgomp() is None:
        pytest.skip("torch is not built with GNU libgomp here")
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    torch.randn(512, 512).tanh_()  # the pool exists, its worker made without the flag
    try:
        yield
    finally:
        denormals.set_flush_denormal(False)
        torch.set_num_threads(before)


def test_the_probe_sees_a_worker_without_the_flag(two_threads: None) -> None:
    assert not denormals.pool_flushes()
    torch.set_flush_denormal(True)  # torch's own call: the calling thread only
    assert not denormals.pool_flushes(), "the probe must reach the pool's other thread"
    torch.set_flush_denormal(False)


def test_set_reaches_every_pool_thread_and_restores(two_threads: None) -> None:
    assert denormals.set_flush_denormal(True)
    assert denormals.pool_flushes()
    subnormal = torch.tensor([0x00400000], dtype=torch.int32).view(torch.float32)
    assert float(subnormal * 1.0) == 0.0  # and on this thread
    assert denormals.set_flush_denormal(False)
    assert not denormals.pool_flushes()
    assert float(subnormal * 1.0) != 0.0


def test_context_restores_torch_default(two_threads: None) -> None:
    with denormals.flush_denormals():
        assert denormals.pool_flushes()
    assert not denormals.pool_flushes()


def test_one_thread_needs_no_pool() -> None:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        assert denormals.set_flush_denormal(True) and denormals.pool_flushes()
        assert denormals.set_flush_denormal(False) and not denormals.pool_flushes()
    finally:
        torch.set_num_threads(before)
