"""Training checkpoints: atomic writes, verified reads, one clear error type.

A checkpoint is a ``torch.save``d dict tagged with :data:`FORMAT` and :data:`FORMAT_VERSION`.  Writes go
through :mod:`quadgen.io.atomic` (a unique temporary file in the destination folder, fsynced, then
``os.replace``d over the target), so a crash or a failed save never leaves a half-written ``last.pt``
(the previous one survives), and a failure names the system's reason (``No space left on device``).
Reads turn every failure (missing, truncated, corrupted, not a checkpoint, other format version) into
:class:`CheckpointError` naming the file and the problem.  ``torch.load(weights_only=False)`` is used
here and nowhere else: the file holds numpy arrays and RNG states besides tensors, so load only
checkpoints you wrote yourself.

The integrity chain (docs/cli.md, "Checkpoint integrity"), checked on the one path every command
reads a checkpoint through (:func:`load_checkpoint`, :func:`actor_from_checkpoint`):

1. the archive: torch writes a zip archive whose every member records a CRC-32, which torch itself
   does not check; :func:`archive_problem` reads them all before anything is unpickled, so a changed
   byte anywhere in the file is refused (``corrupted``) and a file whose end is missing is named
   ``truncated``;
2. the digest: :func:`save_checkpoint` adds an ``integrity`` record, the SHA-256 of
   :func:`quadgen.io.digest.arrays_digest` (the definition the weights file and the generated C share)
   over every tensor and numeric array of the checkpoint by its path, its config, dimensions, meta
   data, the observation kind its actor flies on and the training envelope it carries (``envelope``:
   the ``.envelope.json`` measured for it, when it was sealed with one), plus ``actor_sha256``, the
   digest of the actor's arrays as the weights file and the C hold them.  :func:`verify_integrity`
   recomputes it: a tensor altered and saved again is refused;
3. the actor: :func:`actor_from_checkpoint` refuses NaN or infinite values and values beyond
   :data:`quadgen.codegen.actor_arrays.PLAUSIBLE_ABS` (the bound the actor's C applies too) in any of
   its arrays.

A checkpoint written before the digest (no ``integrity`` record) passes 1 and 3 and is read with one
note on stderr; where a digest is required (``load_checkpoint(..., require_digest=True)``: ``quadgen
export --ship``) it is refused, and :func:`seal_checkpoint` (``quadgen export OLD --seal NEW``) writes
a copy that carries one.
"""

from __future__ import annotations

import json
import os
import pickle
import sys
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from quadgen.codegen.actor_arrays import PLAUSIBLE_ABS
from quadgen.io.atomic import OutputError, describe, replace_by_link, write_with
from quadgen.io.digest import DIGEST_KIND, arrays_digest, as_array
from quadgen.model import layout
from quadgen.rl import networks

if TYPE_CHECKING:
    import torch

    from quadgen.rl.networks import Actor

FORMAT = "quadgen.rl.checkpoint"
FORMAT_VERSION = 1
LAST = "last.pt"
BEST = "best.pt"
#: The key of the integrity record (module docstring, point 2).
INTEGRITY = "integrity"
#: The payload entries the digest covers as canonical JSON (their values are not arrays).
_RECORDED = ("config", "act_dim", "obs_dim", "envelope", "meta", "policy_only")
_ZIP_MAGIC = b"PK\x03\x04"
_noted: set[str] = set()


class CheckpointError(RuntimeError):
    """A checkpoint cannot be written, read or used; the message names the file and the problem."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path, self.problem = Path(path), problem
        super().__init__(f"checkpoint {self.path}: {problem}")


def checkpoint_name(episodes: int) -> str:
    """File name of the numbered checkpoint written after ``episodes`` finished episodes."""
    return f"ckpt_{episodes:06d}.pt"


# ------------------------------------------------------------------------------------- the digest


def _json_bytes(value: Any) -> np.ndarray:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=repr)
    return np.frombuffer(text.encode(), dtype=np.uint8)


def _covered(payload: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """What the digest covers: every tensor and numeric array by its path, the :data:`_RECORDED`
    entries as canonical JSON (names starting with ``@``)."""
    arrays: dict[str, np.ndarray] = {}

    def walk(name: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for key, item in value.items():
                walk(f"{name}.{key}", item)
        elif isinstance(value, list | tuple):
            for i, item in enumerate(value):
                walk(f"{name}[{i}]", item)
        elif hasattr(value, "detach") or isinstance(value, np.ndarray):
            a = as_array(value)
            if a.dtype.kind in "biufc":
                arrays[name] = a

    for key, value in payload.items():
        if key in _RECORDED:
            arrays[f"@{key}"] = _json_bytes(value)
        elif key not in (INTEGRITY, "format", "format_version"):
            walk(key, value)
    return arrays


def observation_kind(data: Mapping[str, Any]) -> str:
    """The observation kind a checkpoint's actor flies on: its config's, else (checkpoints before the
    key) the paper's."""
    return str((data.get("config") or {}).get("observation", "paper"))


def _build_actor(state: Mapping[str, Any], act_dim: int) -> Actor:
    """The actor network holding ``state`` (the torch RNG is left as it was: saving a checkpoint in
    the training loop must not change the run)."""
    import torch

    with torch.random.fork_rng(devices=[]):
        actor = networks.Actor(state["obs_mean"], state["obs_scale"], act_dim=act_dim,
                               hidden=int(state["fc1.weight"].shape[0]), final_init=0.0)
    actor.load_state_dict(state)
    return actor


def _actor_digest(payload: Mapping[str, Any]) -> str | None:
    """``arrays_digest`` of the actor's arrays as exported (the weights file and the C hold these), or
    None for a payload without an actor that fits the network."""
    state = (payload.get("agent") or {}).get("actor") if isinstance(payload.get("agent"), Mapping) else None
    if not isinstance(state, Mapping):
        return None
    try:
        act_dim = int(payload.get("act_dim", state["fc3.weight"].shape[0]))
        on_cpu = {k: v.detach().cpu() if hasattr(v, "detach") else v for k, v in state.items()}  # a CUDA run's
        return arrays_digest(_build_actor(on_cpu, act_dim).export_arrays())
    except (KeyError, RuntimeError, ValueError, TypeError, AttributeError):
        return None


def integrity_record(payload: Mapping[str, Any]) -> dict[str, Any]:
    """The integrity record of ``payload`` (module docstring, point 2)."""
    head = {"digest": DIGEST_KIND, "actor_sha256": _actor_digest(payload),
            "observation": observation_kind(payload) if "agent" in payload else None}
    return {**head, "sha256": arrays_digest({**_covered(payload), "@integrity": _json_bytes(head)})}


def verify_integrity(data: Mapping[str, Any], path: str | Path) -> None:
    """CheckpointError unless the integrity record of ``data`` matches its content."""
    record = data.get(INTEGRITY)
    if not isinstance(record, Mapping):
        raise CheckpointError(path, "carries no digest of its tensors")
    if record.get("digest") != DIGEST_KIND:
        raise CheckpointError(path, f"its digest is of kind {record.get('digest')!r}; this quadgen checks "
                                    f"{DIGEST_KIND!r}")
    head = {k: record.get(k) for k in ("digest", "actor_sha256", "observation")}
    if arrays_digest({**_covered(data), "@integrity": _json_bytes(head)}) != record.get("sha256"):
        raise CheckpointError(path, "its tensors, config or envelope do not match the digest it was saved with "
                                    "(altered or corrupted after it was written): refused")


# ------------------------------------------------------------------------------------ the archive


def archive_problem(path: str | Path) -> str | None:
    """What is wrong with the bytes of a checkpoint file, read as the zip archive torch writes: every
    member against the CRC-32 the archive records (None: intact, or not a zip archive at all, which
    torch.load judges)."""
    path = Path(path)
    size = path.stat().st_size
    if size == 0:
        return "unreadable: an empty file"
    if not zipfile.is_zipfile(path):
        with open(path, "rb") as f:
            if f.read(4) == _ZIP_MAGIC:
                return (f"unreadable: truncated ({size} bytes: the end of its archive is missing, a write or "
                        "copy that did not finish)")
        return None
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, EOFError, ValueError, NotImplementedError, OSError) as exc:
        return f"corrupted: its archive cannot be read ({exc})"
    if bad is not None:
        return (f"corrupted: the bytes of {bad} do not match the CRC-32 its archive records (the file changed "
                "after it was written)")
    return None


def intact_checkpoints(folder: str | Path) -> list[Path]:
    """The numbered checkpoints in ``folder`` whose archive is intact, newest first."""
    out = []
    for path in sorted(Path(folder).glob("ckpt_*.pt"), reverse=True):
        try:
            if path.is_file() and zipfile.is_zipfile(path) and archive_problem(path) is None:
                out.append(path)
        except OSError:
            continue
    return out


# --------------------------------------------------------------------------------- write and read


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (tagged with the format and version, with its integrity record) to ``path``
    atomically."""
    import torch

    path = Path(path)
    body = {k: v for k, v in payload.items() if k not in (INTEGRITY, "format", "format_version")}
    data = {"format": FORMAT, "format_version": FORMAT_VERSION, **body, INTEGRITY: integrity_record(body)}
    try:
        write_with(path, lambda f: torch.save(data, f))
    except OutputError as exc:
        raise CheckpointError(path, f"save failed: {exc.reason}") from exc
    except Exception as exc:
        raise CheckpointError(path, f"save failed: {type(exc).__name__}: {exc}") from exc
    return path


def seal_checkpoint(data: Mapping[str, Any], out: str | Path, envelope: Mapping[str, Any] | None = None) -> Path:
    """Write the checkpoint ``data`` (read by :func:`load_checkpoint`) to ``out`` with its integrity
    record and, given one, the training ``envelope`` it carries; its tensors are written as they were
    read."""
    payload = {k: v for k, v in data.items() if k not in (INTEGRITY, "format", "format_version")}
    if envelope is not None:
        payload["envelope"] = dict(envelope)
    return save_checkpoint(out, payload)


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


def _note_legacy(path: Path) -> None:
    key = os.path.realpath(path)
    if key not in _noted:
        _noted.add(key)
        print(f"note: checkpoint {path} was written before checkpoints carried a digest of their tensors: "
              "its archive and its actor's weights were checked, not its digest (re-save it with "
              f"`quadgen export {path} --seal NEW.pt`)", file=sys.stderr)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu",
                    require_digest: bool = False) -> dict[str, Any]:
    """Read and verify a checkpoint (module docstring, points 1 and 2); CheckpointError for a missing,
    truncated, corrupted, altered, foreign or newer file, and with ``require_digest`` for one written
    before the digest."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(path, "is a folder, not a checkpoint file")
    if not path.is_file():
        raise CheckpointError(path, "no such file")
    try:
        problem = archive_problem(path)
    except OSError as exc:
        raise CheckpointError(path, f"unreadable: {describe(exc)}") from exc
    if problem is not None:
        raise CheckpointError(path, problem)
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
    if INTEGRITY in data:
        verify_integrity(data, path)
    elif require_digest:
        raise CheckpointError(path, "written before checkpoints carried a digest of their tensors, so it cannot "
                                    "be verified: check that it flies (quadgen evaluate) and re-save it with "
                                    f"`quadgen export {path} --seal NEW.pt`")
    else:
        _note_legacy(path)
    return data


def require(data: dict[str, Any], path: str | Path, *keys: str) -> None:
    """CheckpointError unless every key is present."""
    missing = [k for k in keys if k not in data]
    if missing:
        raise CheckpointError(path, f"incomplete: missing {', '.join(missing)}")


def load_actor(path: str | Path, obs_dim: int | None = None, act_dim: int | None = None,
               require_digest: bool = False) -> Actor:
    """The trained actor of a checkpoint (for export and evaluation), in eval mode on the CPU.

    ``obs_dim`` / ``act_dim``: the environment's; a CheckpointError names a mismatch (an actor
    trained for another observation vector) before anything flies."""
    actor = actor_from_checkpoint(load_checkpoint(path, require_digest=require_digest), path)
    check_actor_fits(actor, path, obs_dim, act_dim)
    return actor


def check_actor_fits(actor: Actor, path: str | Path, obs_dim: int | None, act_dim: int | None) -> None:
    """CheckpointError unless the actor takes ``obs_dim`` observations and gives ``act_dim`` actions."""
    if obs_dim is not None and actor.obs_dim != obs_dim:
        raise CheckpointError(path, f"its actor takes {actor.obs_dim} observations, the environment gives {obs_dim}")
    if act_dim is not None and actor.act_dim != act_dim:
        raise CheckpointError(path, f"its actor gives {actor.act_dim} actions, the environment takes {act_dim}")


def check_plausible(arrays: Mapping[str, np.ndarray], path: str | Path) -> None:
    """CheckpointError unless every actor array is finite and within
    :data:`~quadgen.codegen.actor_arrays.PLAUSIBLE_ABS`."""
    for name, value in arrays.items():
        a = np.asarray(value, dtype=np.float64)
        bad = int(np.count_nonzero(~np.isfinite(a)))
        if bad:
            raise CheckpointError(path, f"its actor's {name} holds {bad} NaN or infinite value(s): refused")
        top = float(np.max(np.abs(a))) if a.size else 0.0
        if top > PLAUSIBLE_ABS:
            raise CheckpointError(path, f"its actor's {name} holds {top:.6g}, beyond the plausible bound "
                                        f"{PLAUSIBLE_ABS:g} of a trained actor (corrupted): refused")


def actor_from_checkpoint(data: dict[str, Any], path: str | Path) -> Actor:
    """:func:`load_actor` for a checkpoint already read by :func:`load_checkpoint` (``path`` names it in
    errors): the actor network, its arrays checked (module docstring, point 3) and, where the
    checkpoint records it, their digest."""
    require(data, path, "agent", "config", "act_dim")
    state = data["agent"]["actor"]
    try:
        actor = _build_actor(state, int(data["act_dim"]))
    except (KeyError, RuntimeError, ValueError) as exc:
        raise CheckpointError(path, f"actor state does not fit the actor network: {exc}") from exc
    kind = observation_kind(data)
    if kind not in layout.OBSERVATIONS:
        raise CheckpointError(path, f"unknown observation kind {kind!r} (known: {', '.join(layout.OBSERVATIONS)})")
    arrays = actor.export_arrays()
    check_plausible(arrays, path)
    recorded = (data.get(INTEGRITY) or {}).get("actor_sha256")
    if recorded is not None and arrays_digest(arrays) != recorded:
        raise CheckpointError(path, "its actor's arrays do not match the digest it was saved with: refused")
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
