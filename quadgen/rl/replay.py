"""Experience buffer (table 5: length 1e6): a preallocated ring of transitions in torch memory.

Writes take whole vector-environment batches at once (no Python loop over vehicles) and wrap around
the end of the ring; minibatches are drawn uniformly with replacement from a numpy ``Generator`` so a
seeded run is reproducible and a checkpoint restores the exact sampling stream.

The ring is one float32 torch tensor whose numpy view (``data``) the writes go through, so
:meth:`ReplayBuffer.sample_tensors` gathers a minibatch with one ``index_select`` into a preallocated
batch tensor and hands out its column views: no numpy-to-torch copy, no allocation per gradient step
(for a CUDA learner the ring is mirrored on the device as it is written, and gathered there).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import torch

_FIELDS = ("obs", "act", "rew", "next_obs", "done")


class ReplayBuffer:
    """Ring buffer of ``(obs, act, rew, next_obs, done)``; ``done`` is 1 only for true terminations.

    Time-limit truncations are stored with ``done = 0`` so the critic bootstraps through them.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, dtype: type = np.float32,
                 device: str | torch.device = "cpu") -> None:
        import torch

        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        if np.dtype(dtype) != np.float32:
            raise ValueError(f"the replay ring holds float32 (the learner's type), got {np.dtype(dtype)}")
        self.capacity, self.obs_dim, self.act_dim = int(capacity), int(obs_dim), int(act_dim)
        # One packed row per transition: a minibatch gather touches one or two cache lines per sample
        # instead of five (np.take on the packed rows is ~3x faster than five fancy-index gathers).
        widths = {"obs": obs_dim, "act": act_dim, "rew": 1, "next_obs": obs_dim, "done": 1}
        self._cols: dict[str, slice | int] = {}
        start = 0
        for name, w in widths.items():
            self._cols[name] = start if name in ("rew", "done") else slice(start, start + w)
            start += w
        self.storage = torch.zeros((self.capacity, start), dtype=torch.float32)
        self.data = self.storage.numpy()  # the same memory: writes by numpy, minibatches by torch
        self.device = torch.device(device)
        self.pos = 0    # next slot to write
        self.size = 0   # filled slots
        # the ring the minibatches are gathered from: the host ring itself, or its mirror on the device
        self.device_storage = self.storage if self.device.type == "cpu" else self.storage.to(self.device)
        self._batch: torch.Tensor | None = None  # the preallocated minibatch
        self._batch_views: dict[str, torch.Tensor] = {}

    def _column(self, name: str) -> np.ndarray:
        return self.data[:, self._cols[name]]

    # Column views of the whole ring (capacity rows; the first ``size`` are filled).
    obs = property(lambda self: self._column("obs"))
    act = property(lambda self: self._column("act"))
    rew = property(lambda self: self._column("rew"))
    next_obs = property(lambda self: self._column("next_obs"))
    done = property(lambda self: self._column("done"))

    def __len__(self) -> int:
        return self.size

    def add(
        self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray, done: np.ndarray
    ) -> None:
        """Append a batch of ``n`` transitions (arrays with leading dimension ``n``)."""
        n = len(rew)
        if n == 0:
            return
        columns = [obs, act, np.reshape(rew, (n, 1)), next_obs, np.reshape(done, (n, 1))]
        rows = np.concatenate(columns, axis=1, dtype=self.data.dtype)
        if n > self.capacity:  # only the newest `capacity` survive anyway
            rows, n = rows[-self.capacity:], self.capacity
        end = self.pos + n
        if end <= self.capacity:
            self.data[self.pos:end] = rows
            self._mirror(self.pos, end)
        else:
            split = self.capacity - self.pos
            self.data[self.pos:] = rows[:split]
            self.data[: n - split] = rows[split:]
            self._mirror(self.pos, self.capacity)
            self._mirror(0, n - split)
        self.pos = end % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A uniform minibatch (with replacement) as a dict of (column-view) arrays."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        rows = np.take(self.data, rng.integers(0, self.size, size=batch_size), axis=0)
        return {name: rows[:, col] for name, col in self._cols.items()}

    def sample_tensors(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """The minibatch of :meth:`sample` (the same rows for the same generator state) as torch views.

        ``obs`` ``(M, obs_dim)``, ``act`` ``(M, act_dim)``, ``rew`` and ``done`` ``(M, 1)``, ``next_obs``,
        float32 on ``device``.  They are views of one batch tensor that the next call overwrites.
        """
        import torch

        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        index = torch.from_numpy(rng.integers(0, self.size, size=batch_size)).to(self.device)
        if self._batch is None or self._batch.shape[0] != batch_size:
            self._batch = torch.empty((batch_size, self.storage.shape[1]), device=self.device)
            self._batch_views = {name: self._batch[:, col if isinstance(col, slice) else slice(col, col + 1)]
                                 for name, col in self._cols.items()}
        torch.index_select(self.device_storage, 0, index, out=self._batch)
        return self._batch_views

    def _mirror(self, start: int, end: int) -> None:
        """Copy rows ``start:end`` of the host ring to its device mirror (nothing on the CPU)."""
        if self.device_storage is not self.storage and end > start:
            self.device_storage[start:end].copy_(self.storage[start:end])

    def state_dict(self) -> dict[str, Any]:
        """Compact contents: only the filled part of the ring, plus the write position."""
        out: dict[str, Any] = {name: getattr(self, name)[: self.size].copy() for name in _FIELDS}
        out.update(capacity=self.capacity, pos=self.pos, size=self.size)
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore contents saved by :meth:`state_dict` (same capacity and dimensions required)."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay capacity {state['capacity']} in the state, {self.capacity} here")
        size, pos = int(state["size"]), int(state["pos"])
        for name in _FIELDS:
            arr = np.asarray(state[name])
            want = (size,) + getattr(self, name).shape[1:]
            if arr.shape != want:
                raise ValueError(f"replay field '{name}' has shape {arr.shape}, expected {want}")
            self.data[:size, self._cols[name]] = arr
        self._mirror(0, size)
        self.size, self.pos = size, pos
