"""Experience buffer (table 5: length 1e6): a preallocated numpy ring of transitions.

Writes take whole vector-environment batches at once (no Python loop over vehicles) and wrap around
the end of the ring; minibatches are drawn uniformly with replacement from a numpy ``Generator`` so a
seeded run is reproducible and a checkpoint restores the exact sampling stream.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_FIELDS = ("obs", "act", "rew", "next_obs", "done")


class ReplayBuffer:
    """Ring buffer of ``(obs, act, rew, next_obs, done)``; ``done`` is 1 only for true terminations.

    Time-limit truncations are stored with ``done = 0`` so the critic bootstraps through them.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, dtype: type = np.float32) -> None:
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity, self.obs_dim, self.act_dim = int(capacity), int(obs_dim), int(act_dim)
        # One packed row per transition: a minibatch gather touches one or two cache lines per sample
        # instead of five (np.take on the packed rows is ~3x faster than five fancy-index gathers).
        widths = {"obs": obs_dim, "act": act_dim, "rew": 1, "next_obs": obs_dim, "done": 1}
        self._cols: dict[str, slice | int] = {}
        start = 0
        for name, w in widths.items():
            self._cols[name] = start if name in ("rew", "done") else slice(start, start + w)
            start += w
        self.data = np.zeros((self.capacity, start), dtype)
        self.pos = 0    # next slot to write
        self.size = 0   # filled slots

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
        else:
            split = self.capacity - self.pos
            self.data[self.pos:] = rows[:split]
            self.data[: n - split] = rows[split:]
        self.pos = end % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A uniform minibatch (with replacement) as a dict of (column-view) arrays."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        rows = np.take(self.data, rng.integers(0, self.size, size=batch_size), axis=0)
        return {name: rows[:, col] for name, col in self._cols.items()}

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
        self.size, self.pos = size, pos
