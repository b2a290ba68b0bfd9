"""Torch's intra-op thread count while an actor flies or learns on a small batch.

The actor's layers (a few dozen vehicles x 128) gain nothing from more threads, and on a loaded 2-core
machine torch's thread pool waits for the busy core: measured here (docs/training_speed.md), one
gradient step at batch 256 took 5-7 ms on one thread and 26-44 ms on two with the other core busy;
the robustness runner measured 0.15 ms against 2.9 ms per actor forward pass.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """``torch.set_num_threads(1)`` inside the block, the previous count restored after it."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)
