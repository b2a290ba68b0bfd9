"""Training checkpoints: atomic writes, validated reads, one clear error type.

A checkpoint is a ``torch.save``d dict tagged with :data:`FORMAT` and :data:`FORMAT_VERSION`.  Writes go
through :mod:`quadgen.io.atomic` (a unique temporary file in the destination folder, fsynced, then
``os.replace``d over the target), so a crash or a failed save never leaves a half-written ``last.pt``
(the previous one survives), and a failure names the system's reason (``No space left on device``).
Reads
turn every failure (missing, truncated, not a checkpoint, other format version) into
:class:`CheckpointError` naming the file and the problem.  ``torch.load(weights_only=False)`` is used
here and nowhere else: the file holds numpy arrays and RNG states besides tensors, so load only
checkpoints you wrote yourself.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadgen.io.atomic import OutputError, describe, replace_by_link, write_with
from quadgen.model import layout
from quadgen.rl import networks

if TYPE_CHECKING:
    import torch

    from quadgen.rl.networks import Actor

FORMAT = "quadgen.rl.checkpoint"
FORMAT_VERSION = 1
LAST = "last.pt"
BEST = "best.pt"


class CheckpointError(RuntimeError):
    """A checkpoint cannot be written, read or used; the message names the file and the problem."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path, self.problem = Path(path), problem
        super().__init__(f"checkpoint {self.path}: {problem}")


def checkpoint_name(episodes: int) -> str:
    """File name of the numbered checkpoint written after ``episodes`` finished episodes."""
    return f"ckpt_{episodes:06d}.pt"


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (tagged with the format and version) to ``path`` atomically."""
    import torch

    path = Path(path)
    data = {"format": FORMAT, "format_version": FORMAT_VERSION, **payload}
    try:
        write_with(path, lambda f: torch.save(data, f))
    except OutputError as exc:
        raise CheckpointError(path, f"save failed: {exc.reason}") from exc
    except Exception as exc:
        raise CheckpointError(path, f"save failed: {type(exc).__name__}: {exc}") from exc
    return path


def publish_last(ckpt: str | Path, out_dir: str | Path, name: str | None = None) -> Path:
    """Make ``out_dir/last.pt`` (or ``out_dir/<name>``) the complete checkpoint ``ckpt``.

    A hard link (else a copy) under a temporary name, then an atomic rename over ``last.pt``.
    """
    ckpt, out_dir = Path(ckpt), Path(out_dir)
    last = out_dir / (name or LAST)
    try:
        return replace_by_link(ckpt, last)
    except OSError as exc:
        raise CheckpointError(last, f"could not publish {ckpt.name}: {describe(exc)}") from exc


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read and check a checkpoint; CheckpointError for a missing, truncated, foreign or newer file."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(path, "is a folder, not a checkpoint file")
    if not path.is_file():
        raise CheckpointError(path, "no such file")
    import torch  # after the checks: a missing file is refused without it

    try:
        data = torch.load(path, map_location=map_location, weights_only=False)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile,
            AttributeError, ImportError, IndexError, KeyError, TypeError) as exc:
        raise CheckpointError(
            path, f"unreadable (truncated or not a torch file): {type(exc).__name__}: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(path, f"not a quadgen training checkpoint (no format tag {FORMAT!r})")
    version = data.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(path, f"format version {version!r}, this quadgen reads {FORMAT_VERSION}")
    return data


def require(data: dict[str, Any], path: str | Path, *keys: str) -> None:
    """CheckpointError unless every key is present."""
    missing = [k for k in keys if k not in data]
    if missing:
        raise CheckpointError(path, f"incomplete: missing {', '.join(missing)}")


def load_actor(path: str | Path, obs_dim: int | None = None, act_dim: int | None = None) -> Actor:
    """The trained actor of a checkpoint (for export and evaluation), in eval mode on the CPU.

    ``obs_dim`` / ``act_dim``: the environment's; a CheckpointError names a mismatch (an actor
    trained for another observation vector) before anything flies."""
    actor = actor_from_checkpoint(load_checkpoint(path), path)
    check_actor_fits(actor, path, obs_dim, act_dim)
    return actor


def check_actor_fits(actor: Actor, path: str | Path, obs_dim: int | None, act_dim: int | None) -> None:
    """CheckpointError unless the actor takes ``obs_dim`` observations and gives ``act_dim`` actions."""
    if obs_dim is not None and actor.obs_dim != obs_dim:
        raise CheckpointError(path, f"its actor takes {actor.obs_dim} observations, the environment gives {obs_dim}")
    if act_dim is not None and actor.act_dim != act_dim:
        raise CheckpointError(path, f"its actor gives {actor.act_dim} actions, the environment takes {act_dim}")


def actor_from_checkpoint(data: dict[str, Any], path: str | Path) -> Actor:
    """:func:`load_actor` for a checkpoint already read by :func:`load_checkpoint` (``path`` names it in errors)."""
    require(data, path, "agent", "config", "act_dim")
    state = data["agent"]["actor"]
    try:
        actor = networks.Actor(state["obs_mean"], state["obs_scale"], act_dim=int(data["act_dim"]),
                               hidden=int(state["fc1.weight"].shape[0]), final_init=0.0)
        actor.load_state_dict(state)
    except (KeyError, RuntimeError, ValueError) as exc:
        raise CheckpointError(path, f"actor state does not fit the actor network: {exc}") from exc
    kind = (data["config"] or {}).get("observation", "paper")  # checkpoints before the key: the paper's
    if kind not in layout.OBSERVATIONS:
        raise CheckpointError(path, f"unknown observation kind {kind!r} (known: {', '.join(layout.OBSERVATIONS)})")
    actor.observation = kind  # what the actor was trained on; policies and flights follow it
    return actor.eval()


def prune_checkpoints(out_dir: str | Path, keep: int) -> None:
    """Delete all but the newest ``keep`` numbered checkpoints (``keep`` = 0 keeps all)."""
    if keep <= 0:
        return
    for old in sorted(Path(out_dir).glob("ckpt_*.pt"))[:-keep]:
        old.unlink(missing_ok=True)


def save_policy(checkpoint: str | Path, out: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """A small, shippable checkpoint holding only what evaluation and export need (actor, config).

    ``load_actor`` reads it like a full training checkpoint; ``--resume`` does not (no buffer)."""
    data = load_checkpoint(checkpoint)
    require(data, checkpoint, "agent", "config", "act_dim")
    payload = {"agent": {"actor": data["agent"]["actor"]}, "config": data["config"], "act_dim": data["act_dim"],
               "policy_only": True, "meta": dict(meta or {})}
    return save_checkpoint(out, payload)
