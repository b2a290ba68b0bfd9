"""Flight metrics of the attitude-error norm ||e_eta||, sampled at the agent steps.

The paper scores a flight by the RMSE of ||e_eta|| over the 45 s (tables 6 and 7) and by the step
counts over the six reward bins of eq (26), whose reward sum is the training baseline (docs/spec.md
section 5).  The bin edges and rewards come from :mod:`quadgen.model.reward` (one definition).

Every function takes an error series of shape ``(..., T)`` and reduces over the last axis, so a batch
of N flights ``(N, T)`` gives ``(N,)`` (``(N, 6)`` for the counts).

A non-finite error (a diverged flight) is counted in the worst bin (eq 26's -25), where
:func:`quadgen.model.reward.bin_index` would put NaN in the best one; RMSE and maximum propagate it.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.io.atomic import write_text
from quadgen.model.reward import BIN_LABELS, BIN_LOWER, BIN_REWARD

__all__ = [
    "FlightMetrics",
    "bin_counts",
    "bin_indices",
    "error_norm",
    "max_err",
    "read_timeseries_csv",
    "reward_from_counts",
    "reward_sum",
    "rmse",
    "step_rewards",
    "write_timeseries_csv",
]

N_BINS = len(BIN_REWARD)
# Ascending edges of the bins: (1e-4, 5e-4, 1e-3, 1e-2, 4e-2).
_EDGES_ASC = np.array(BIN_LOWER[::-1], dtype=float)
_REWARDS = np.array(BIN_REWARD, dtype=float)


def _errors(err: Any) -> np.ndarray:
    e = np.asarray(err, dtype=float)
    if e.ndim == 0:
        e = e.reshape(1)
    if e.shape[-1] == 0:
        raise ValueError("the error series is empty")
    return e


def error_norm(e_eta: Any) -> np.ndarray:
    """||e_eta|| over the last axis of an attitude-error array (..., 3) (rad)."""
    e = np.asarray(e_eta, dtype=float)
    if e.shape[-1] != 3:
        raise ValueError(f"attitude errors must have 3 components on the last axis, got shape {e.shape}")
    return np.sqrt(np.sum(e * e, axis=-1))


def rmse(err: Any) -> np.ndarray | float:
    """Root mean square of ||e_eta|| over the last axis."""
    e = _errors(err)
    out = np.sqrt(np.mean(e * e, axis=-1))
    return float(out) if out.ndim == 0 else out


def max_err(err: Any) -> np.ndarray | float:
    """Maximum of ||e_eta|| over the last axis (NaN if any sample is NaN)."""
    e = _errors(err)
    out = np.max(e, axis=-1)
    return float(out) if out.ndim == 0 else out


def bin_indices(err: Any) -> np.ndarray:
    """Eq (26) bin of every sample, 0 = worst (>= 0.04) ... 5 = best (<= 1e-4); same shape as ``err``.

    Identical to :func:`quadgen.model.reward.bin_index` on every finite value and at every edge:
    [0.04, inf) -> 0, [0.01, 0.04) -> 1, [0.001, 0.01) -> 2, [0.0005, 0.001) -> 3,
    (0.0001, 0.0005) -> 4, (-inf, 0.0001] -> 5.  Non-finite values (NaN) -> 0.
    """
    e = np.asarray(err, dtype=float)
    # Edges above the lowest are closed below: count how many of them are <= e (side="right");
    # the lowest edge (1e-4) belongs to the best bin, so it counts only when exceeded.
    above = np.searchsorted(_EDGES_ASC[1:], e, side="right") + (e > _EDGES_ASC[0])
    idx = (N_BINS - 1) - above
    return np.where(np.isnan(e), 0, idx).astype(np.intp)


def bin_counts(err: Any) -> np.ndarray:
    """Step counts over the six bins (worst first), shape (..., 6), int."""
    idx = bin_indices(_errors(err))
    return np.stack([np.count_nonzero(idx == b, axis=-1) for b in range(N_BINS)], axis=-1).astype(np.int64)


def step_rewards(err: Any) -> np.ndarray:
    """Eq (26) reward of every sample."""
    return _REWARDS[bin_indices(err)]


def reward_from_counts(counts: Any) -> np.ndarray | float:
    """Reward sum of bin counts (..., 6): sum_i counts_i * BIN_REWARD_i."""
    c = np.asarray(counts, dtype=float)
    if c.shape[-1] != N_BINS:
        raise ValueError(f"bin counts must have {N_BINS} entries on the last axis, got shape {c.shape}")
    out = c @ _REWARDS
    return float(out) if np.ndim(out) == 0 else out


def reward_sum(err: Any) -> np.ndarray | float:
    """Sum of the eq (26) rewards over the last axis (the episode reward)."""
    return reward_from_counts(bin_counts(err))


@dataclass(frozen=True)
class FlightMetrics:
    """Scalar metrics of one flight's ||e_eta|| series (rad)."""

    rmse: float
    max_err: float
    mean_err: float
    bin_counts: tuple[int, ...]
    reward_sum: float
    n_steps: int

    @classmethod
    def from_errors(cls, err: Any) -> FlightMetrics:
        """Metrics of a 1-D series of ||e_eta|| at the agent steps."""
        e = _errors(err)
        if e.ndim != 1:
            raise ValueError(f"FlightMetrics takes one flight (a 1-D series), got shape {e.shape}")
        counts = bin_counts(e)
        return cls(
            rmse=float(rmse(e)), max_err=float(max_err(e)), mean_err=float(np.mean(e)),
            bin_counts=tuple(int(c) for c in counts), reward_sum=float(reward_from_counts(counts)),
            n_steps=int(e.size),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (bin counts also keyed by their eq (26) labels)."""
        return {
            "rmse": self.rmse,
            "max_err": self.max_err,
            "mean_err": self.mean_err,
            "bin_counts": list(self.bin_counts),
            "bins": dict(zip(BIN_LABELS, self.bin_counts, strict=True)),
            "reward_sum": self.reward_sum,
            "n_steps": self.n_steps,
        }


# --------------------------------------------------------------------------------------------------
# Time series files
# --------------------------------------------------------------------------------------------------


def write_timeseries_csv(path: str | Path, columns: dict[str, Any]) -> Path:
    """Write equally long 1-D columns as CSV (header row, then rows), atomically.

    The file is written through :mod:`quadgen.io.atomic` (a temporary name in the same folder, then
    ``os.replace``), so a reader never sees a half-written file.  Floats are written in their shortest
    form that reads back to the same double (``repr``: ``0.05``, not ``0.050000000000000003``).
    """
    if not columns:
        raise ValueError("no columns to write")
    names = list(columns)
    for name in names:
        if not isinstance(name, str) or not name or any(c in name for c in ',"\n\r'):
            raise ValueError(f"column names must be non-empty strings without commas or quotes, got {name!r}")
    arrays = [np.asarray(columns[n]) for n in names]
    for n, a in zip(names, arrays, strict=True):
        if a.ndim != 1:
            raise ValueError(f"column {n!r} must be 1-D, got shape {a.shape}")
    lengths = {a.shape[0] for a in arrays}
    if len(lengths) != 1:
        sizes = ", ".join(f"{n}: {a.shape[0]}" for n, a in zip(names, arrays, strict=True))
        raise ValueError(f"columns must have equal lengths, got {sizes}")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(names)
    cells = []
    for a in arrays:
        if np.issubdtype(a.dtype, np.integer) or a.dtype == bool:
            cells.append([str(int(v)) for v in a])
        else:
            cells.append([repr(float(v) + 0.0) for v in a])  # + 0.0: -0.0 is written 0.0
    writer.writerows(zip(*cells, strict=True))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, buf.getvalue(), newline="")
    return path


def read_timeseries_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a file written by :func:`write_timeseries_csv` into float columns."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty file")
    names = rows[0]
    data = np.array(rows[1:], dtype=float).reshape(len(rows) - 1, len(names))
    return {n: data[:, i] for i, n in enumerate(names)}
