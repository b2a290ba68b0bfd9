"""The actor's weights as data: the array file the actor's C is rendered from (no torch, no pickle).

``quadgen export`` writes it from a checkpoint; ``make codegen`` reads the one shipped beside the
default agent, ``quadgen/data/default_agent.pt.actor.json``.  The format (docs/codegen.md):

- JSON, UTF-8, keys in a fixed order: ``format`` ("quadgen-actor-weights"), ``version`` (2),
  ``network`` ("12-128-128-5"), ``observation`` (the kind of observation vector the actor was
  trained on, quadgen/model/observation.py; the autopilot computes that one), ``source`` (the
  checkpoint, repository-relative or its file name), ``checkpoint_sha256`` and ``envelope_sha256``
  (SHA-256 of the checkpoint's bytes and of its ``.envelope.json``, or null), ``digest_kind`` and
  ``arrays_digest`` (:func:`quadgen.io.digest.arrays_digest` of the float32 arrays below: the digest
  the generated C carries, checked when the file is read), ``arrays``;
- ``arrays``: every array of :data:`quadgen.codegen.actor_arrays.ALL_SHAPES` (the network of eqs
  24-25 and the training envelope of the run-time guard), vectors as one JSON list, matrices one row
  per line;
- each number is the shortest decimal that reads back, through a double, to the very float32 of the
  network (checked when written), so the bytes are a pure function of the weights.

The two hashes tie the file to the checkpoint it was exported from without unpickling it:
:func:`shipped_weights` refuses a weights file whose checkpoint or envelope has been replaced since;
the arrays' digest ties the numbers to themselves (a hand-edited weight is refused when read) and to
the C rendered from them (``quadgen codegen --check``, :mod:`quadgen.codegen.actor_integrity`).
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.codegen.actor_arrays import ALL_SHAPES, N_ACT, N_H1, N_H2, N_OBS, ActorArraysError, check_arrays
from quadgen.codegen.paths import DEFAULT_AGENT, repo_relative
from quadgen.data.artefacts import ENVELOPE_SUFFIX, WEIGHTS_SUFFIX
from quadgen.io.digest import DIGEST_KIND, arrays_digest

FORMAT = "quadgen-actor-weights"
#: 2: the arrays' digest recorded (version 1 files are exported again with `quadgen export`).
VERSION = 2
NETWORK = f"{N_OBS}-{N_H1}-{N_H2}-{N_ACT}"
#: What follows a checkpoint's name in the names of its weights data and of its envelope (quadgen/data/artefacts.py).
SUFFIX = WEIGHTS_SUFFIX
#: The source named in generated files when no agent is shipped (a fresh fork without one).
RANDOM_SOURCE = "a fixed-seed random actor, no trained agent shipped"
#: The paper's observation vector, the kind of every checkpoint that does not name one.
PAPER_OBSERVATION = "paper"
_KIND = re.compile(r"[a-z][a-z0-9_]*")


class WeightsError(ValueError):
    """A weights file that cannot be read, or that does not belong to the checkpoint beside it."""


@dataclass(frozen=True)
class ActorWeights:
    """The arrays of the deployed actor and where they came from."""

    arrays: dict[str, np.ndarray]
    source: str
    checkpoint_sha256: str | None = None
    envelope_sha256: str | None = None
    observation: str = PAPER_OBSERVATION

    def __post_init__(self) -> None:
        if not isinstance(self.observation, str) or not _KIND.fullmatch(self.observation):
            raise WeightsError(f"observation kind {self.observation!r} is not a name (a-z, 0-9, _)")

    @property
    def digest(self) -> str:
        """:func:`quadgen.io.digest.arrays_digest` of every float32 array of the actor's C."""
        return arrays_digest(check_arrays(self.arrays))


def weights_path(checkpoint: str | Path) -> Path:
    """Where the weights of ``checkpoint`` are stored: ``<checkpoint>.actor.json`` beside it."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.name + SUFFIX)


def envelope_file(checkpoint: str | Path) -> Path:
    """The training envelope stored beside ``checkpoint`` (quadgen/deploy/envelope.py)."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.name + ENVELOPE_SUFFIX)


def sha256_file(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _number(v: np.float32) -> str:
    """The shortest decimal that reads back (as a double, then float32) to ``v``."""
    a = abs(float(v))
    if a == 0.0 or 1e-4 <= a < 1e7:
        text = np.format_float_positional(v, unique=True, trim="0")
    else:
        text = np.format_float_scientific(v, unique=True, trim="0")
    if np.float32(float(text)) != v:  # double rounding; the double's repr is exact
        text = repr(float(v))
    return text


def _row(values: np.ndarray) -> str:
    return "[" + ", ".join(_number(v) for v in values) + "]"


def dumps(weights: ActorWeights) -> str:
    """The file's text: deterministic bytes for the same weights and provenance."""
    arrays = check_arrays(weights.arrays)
    if "\n" in weights.source:
        raise WeightsError("the source of actor weights is one line")
    head = {
        "format": FORMAT, "version": VERSION, "network": NETWORK, "observation": weights.observation,
        "source": weights.source,
        "checkpoint_sha256": weights.checkpoint_sha256, "envelope_sha256": weights.envelope_sha256,
        "digest_kind": DIGEST_KIND, "arrays_digest": arrays_digest(arrays),
    }
    lines = ["{"] + [f"  {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()] + ['  "arrays": {']
    names = list(ALL_SHAPES)
    for i, name in enumerate(names):
        a = arrays[name]
        comma = "," if i < len(names) - 1 else ""
        if a.ndim == 1:
            lines.append(f"    {json.dumps(name)}: {_row(a)}{comma}")
        else:
            rows = [f"      {_row(r)}" for r in a]
            lines.append(f"    {json.dumps(name)}: [")
            lines.append(",\n".join(rows))
            lines.append(f"    ]{comma}")
    lines += ["  }", "}"]
    return "\n".join(lines) + "\n"


def loads(text: str, name: str = "actor weights") -> ActorWeights:
    """Parse and validate a weights file's text (``name`` for the error messages)."""
    try:
        data: Any = json.loads(text)
    except json.JSONDecodeError as exc:
        raise WeightsError(f"{name} is not JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise WeightsError(f"{name} is not a quadgen actor weights file (format {FORMAT!r})")
    if data.get("version") != VERSION:
        raise WeightsError(f"{name} has version {data.get('version')!r}; this quadgen reads version {VERSION} "
                           "(export the checkpoint again with `quadgen export`)")
    if data.get("network") != NETWORK:
        raise WeightsError(f"{name} holds a {data.get('network')} network; the deployed actor is {NETWORK}")
    raw = data.get("arrays")
    if not isinstance(raw, dict) or set(raw) != set(ALL_SHAPES):
        raise WeightsError(f"{name} must hold exactly the arrays {', '.join(ALL_SHAPES)}")
    try:
        arrays = check_arrays({k: np.array(v, dtype=np.float64).astype(np.float32) for k, v in raw.items()})
    except (ActorArraysError, TypeError, ValueError) as exc:
        raise WeightsError(f"{name}: {exc}") from None
    if data.get("digest_kind") != DIGEST_KIND:
        raise WeightsError(f"{name} has digest kind {data.get('digest_kind')!r}; this quadgen reads {DIGEST_KIND!r}")
    digest = arrays_digest(arrays)
    if data.get("arrays_digest") != digest:
        raise WeightsError(f"{name}: its arrays do not match their recorded digest {data.get('arrays_digest')!r} "
                           f"(they give {digest}): edited by hand? export the checkpoint again with `quadgen export`")
    return ActorWeights(arrays, str(data.get("source", "")), data.get("checkpoint_sha256"),
                        data.get("envelope_sha256"), data.get("observation", PAPER_OBSERVATION))


def read(path: str | Path) -> ActorWeights:
    """A weights file from disk."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise WeightsError(f"cannot read actor weights {repo_relative(path)}: {exc.strerror or exc}") from None
    return loads(text, repo_relative(path))


def of_checkpoint(arrays: Mapping[str, np.ndarray], checkpoint: str | Path, source: str | None = None,
                  observation: str = PAPER_OBSERVATION) -> ActorWeights:
    """The weights record of ``arrays`` exported from ``checkpoint`` (hashes of the checkpoint and of
    the envelope beside it, as they are on disk now)."""
    checkpoint = Path(checkpoint)
    env = envelope_file(checkpoint)
    return ActorWeights(
        check_arrays(arrays), source if source is not None else repo_relative(checkpoint),
        sha256_file(checkpoint), sha256_file(env) if env.is_file() else None, observation)


def verify(weights: ActorWeights, checkpoint: str | Path) -> None:
    """Raise :class:`WeightsError` unless ``weights`` were exported from ``checkpoint`` and the
    envelope beside it as they are on disk now."""
    checkpoint = Path(checkpoint)
    hint = f"run `quadgen export {repo_relative(checkpoint)} --ship` to write its actor weights again"
    if weights.checkpoint_sha256 != sha256_file(checkpoint):
        raise WeightsError(f"{repo_relative(weights_path(checkpoint))} was not exported from "
                           f"{repo_relative(checkpoint)} as it is now (checkpoint replaced): {hint}")
    env = envelope_file(checkpoint)
    env_sha = sha256_file(env) if env.is_file() else None
    if weights.envelope_sha256 != env_sha:
        raise WeightsError(f"{repo_relative(weights_path(checkpoint))} was not exported with the training "
                           f"envelope {repo_relative(env)} as it is now: {hint}")


def shipped_weights(checkpoint: str | Path = DEFAULT_AGENT) -> ActorWeights | None:
    """The weights ``make codegen`` renders: those beside the shipped agent, checked against it.

    None when neither the agent nor its weights are there (the C then gets a fixed-seed random
    actor); a :class:`WeightsError` when the weights are missing, unreadable or stale.
    """
    checkpoint = Path(checkpoint)
    path = weights_path(checkpoint)
    if not path.is_file():
        if checkpoint.is_file():
            raise WeightsError(f"{repo_relative(checkpoint)} has no actor weights {repo_relative(path)}: run "
                               f"`quadgen export {repo_relative(checkpoint)} --ship`")
        return None
    weights = read(path)
    if checkpoint.is_file():
        verify(weights, checkpoint)
    return weights
