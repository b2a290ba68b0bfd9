"""``quadgen export``'s work: the actor of a checkpoint, the deployable C set, the shipped agent.

- :func:`load_actor_arrays`: ``Actor.export_arrays()`` of a checkpoint (default: the agent shipped
  for a scenario, quadgen.rl.shipped) with the training envelope stored beside it.
- :func:`export_set`: the complete deployable C set for that actor (controller, autopilot, actor and
  their headers, :data:`quadgen.codegen.render.FLIGHT_FILES`) and its weights data file, rendered by
  code generation and written atomically into a folder (default ``build/export``), never into
  ``generated/``: the committed tree stays what ``make codegen`` gives.
- :func:`ship_agent`: replace the shipped default agent: the checkpoint and its envelope copied to
  ``quadgen/data/default_agent.pt(.envelope.json)``, its weights data written beside them, and
  ``generated/`` rendered again, so that ``quadgen codegen --check`` passes afterwards.  Only a
  checkpoint that carries the digest of its tensors is shipped (quadgen.rl.checkpoint).
- :func:`seal`: a copy of a checkpoint that carries its digest and its envelope (``quadgen export
  CHECKPOINT --seal OUT``), for a checkpoint written before the digest.

Every checkpoint is read through quadgen.rl.checkpoint, which verifies it (its archive, its digest,
its actor's weights finite and plausible).  Every check comes before the first write (the checkpoint
loads, verifies and fits the deployed network, the envelope is valid and its own, everything
renders, every output folder is writable) and every file is written through :mod:`quadgen.io.atomic`.
``--ship`` is all-or-nothing (:class:`quadgen.io.rollback.Rollback`): a refused checkpoint writes
nothing, and a write that fails puts every file it replaced back as it was.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.codegen import actor_weights
from quadgen.codegen.actor_arrays import ActorArraysError, check_arrays
from quadgen.codegen.actor_weights import PAPER_OBSERVATION, ActorWeights, WeightsError, sha256_file
from quadgen.codegen.paths import DATA, generated_dir, generated_is_shipped, is_inside, repo_relative
from quadgen.codegen.render import render_all, render_flight
from quadgen.codegen.writer import write
from quadgen.data import artefacts
from quadgen.deploy.actor_export import write_files
from quadgen.deploy.envelope import (
    envelope_arrays,
    envelope_json,
    envelope_path,
    load_envelope,
    measure_envelope,
    measure_envelope_randomized,
    save_envelope,
    stored_envelope,
)
from quadgen.io.atomic import copy_file, write_bytes, write_text
from quadgen.io.outputs import check_output_dir
from quadgen.io.rollback import Rollback
from quadgen.model.params import Params, load_params
from quadgen.rl.checkpoint import CheckpointError, actor_from_checkpoint, load_checkpoint, seal_checkpoint
from quadgen.rl.shipped import shipped_agent

__all__ = ["DEFAULT_OUT", "EXPORT_WEIGHTS", "CheckpointActor", "ExportError", "ShipResult", "checkpoint_actor",
           "export_set", "load_actor_arrays", "load_network", "seal", "ship_agent"]

#: Where ``quadgen export`` writes without ``--out`` (relative to the working folder).
DEFAULT_OUT = Path("build") / "export"
#: The weights data file written next to an exported C set.
EXPORT_WEIGHTS = "quadgen_actor.json"
#: The name of the shipped default agent in quadgen/data.
SHIPPED_NAME = artefacts.DEFAULT_AGENT


class ExportError(RuntimeError):
    """The actor cannot be loaded, rendered or written; the message says what and where."""


def _read(checkpoint: Path, require_digest: bool = False) -> dict[str, Any]:
    """The checkpoint, read and verified (quadgen.rl.checkpoint.load_checkpoint)."""
    try:
        return load_checkpoint(checkpoint, require_digest=require_digest)
    except CheckpointError as exc:
        raise ExportError(str(exc)) from None


def _network(data: dict[str, Any], checkpoint: Path) -> tuple[dict[str, np.ndarray], str]:
    """The actor arrays of checkpoint ``data`` (without its envelope), checked against the deployed
    network, and the observation kind it was trained on."""
    try:
        actor = actor_from_checkpoint(data, checkpoint)
        arrays = actor.export_arrays()
        kind = str(getattr(actor, "observation", PAPER_OBSERVATION))
        return {k: v for k, v in check_arrays(arrays).items() if k in arrays}, kind
    except CheckpointError as exc:
        raise ExportError(str(exc)) from None
    except ActorArraysError as exc:
        raise ExportError(f"checkpoint {checkpoint}: actor does not fit the deployed 12-128-128-5 network: {exc}") \
            from None


def load_network(checkpoint: Path) -> tuple[dict[str, np.ndarray], str]:
    """The actor arrays of a checkpoint (without its envelope), checked against the deployed network,
    and the observation kind it was trained on."""
    return _network(_read(checkpoint), checkpoint)


def _trained_randomize(data: Mapping[str, Any]) -> dict[str, Any]:
    """The ``[randomize]`` table the checkpoint was trained with ({} for none or an older checkpoint)."""
    table = (data.get("config") or {}).get("randomize") or {}
    return dict(table) if isinstance(table, Mapping) else {}


def _envelope(checkpoint: Path, data: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any] | None]:
    """The envelope arrays of ``checkpoint`` (empty without one) and its record
    (quadgen.deploy.envelope.stored_envelope: its own, measured on the actor's observation kind)."""
    try:
        return load_envelope(checkpoint, data), stored_envelope(checkpoint, data)
    except CheckpointError as exc:
        raise ExportError(str(exc)) from None


@dataclass(frozen=True)
class CheckpointActor:
    """The deployable actor of a checkpoint: every array of the actor's C, where it came from and the
    observation kind it flies on."""

    arrays: dict[str, np.ndarray]
    source: str
    observation: str
    checkpoint: Path

    def weights(self) -> ActorWeights:
        """The weights data record (with the hashes of the checkpoint and its envelope)."""
        return actor_weights.of_checkpoint(self.arrays, self.checkpoint, self.source, self.observation)


def checkpoint_actor(checkpoint: Path | str | None = None, scenario: str = "nominal") -> CheckpointActor:
    """The actor of a checkpoint (default: the agent shipped for ``scenario``, see
    :func:`quadgen.rl.shipped.shipped_agent`) with the training envelope stored beside it."""
    path = Path(checkpoint) if checkpoint is not None else shipped_agent(scenario)
    if checkpoint is None and not path.is_file():
        raise ExportError(
            f"no default agent shipped at {repo_relative(path)}: pass a checkpoint "
            "(e.g. runs/<name>/last.pt from `quadgen train`)")
    data = _read(path)
    network, kind = _network(data, path)
    try:
        arrays = check_arrays({**network, **_envelope(path, data)[0]})
    except ActorArraysError as exc:
        raise ExportError(f"training envelope {envelope_path(path)}: {exc}") from None
    return CheckpointActor(arrays, repo_relative(path), kind, path)


def load_actor_arrays(checkpoint: Path | str | None = None,
                      scenario: str = "nominal") -> tuple[dict[str, np.ndarray], str]:
    """``(arrays, source)`` of :func:`checkpoint_actor`: every array of the actor's C and the
    checkpoint's name (repository-relative, or its file name)."""
    actor = checkpoint_actor(checkpoint, scenario)
    return actor.arrays, actor.source


def _refuse_generated(out_dir: Path) -> None:
    if is_inside(out_dir, generated_dir()):
        raise ExportError(
            f"{out_dir} holds the generated tree, which `make codegen` owns: export into another folder "
            f"(default {DEFAULT_OUT}), or replace the shipped agent with `quadgen export CHECKPOINT --ship`")


def export_set(actor: CheckpointActor | ActorWeights, out_dir: Path, params: Params | None = None) -> dict[str, Path]:
    """Render the deployable C set for ``actor`` and ``params`` and write it with the actor's weights
    data file (:data:`EXPORT_WEIGHTS`) into ``out_dir``; ``{file name: path}``."""
    out_dir = Path(out_dir)
    _refuse_generated(out_dir)
    try:
        weights = actor.weights() if isinstance(actor, CheckpointActor) else actor
        files = render_flight(params, weights)
        files[EXPORT_WEIGHTS] = actor_weights.dumps(weights)
    except (ActorArraysError, WeightsError) as exc:
        raise ExportError(f"actor from {actor.source}: {exc}") from None
    check_output_dir(out_dir)
    return write_files(files, out_dir)


@dataclass
class ShipResult:
    """What :func:`ship_agent` did."""

    checkpoint: Path
    weights: Path
    envelope: Path | None
    envelope_measured: bool
    envelope_randomized: bool = False
    generated_changed: list[str] = field(default_factory=list)
    copied: list[Path] = field(default_factory=list)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def ship_agent(checkpoint: Path, data_dir: Path | None = None, generated: Path | None = None,
               measure: Mapping[str, Any] | None = None) -> ShipResult:
    """Make ``checkpoint`` the shipped default agent and render ``generated/`` from it.

    ``data_dir`` (default quadgen/data) receives ``default_agent.pt`` (the checkpoint's bytes, which
    must carry their digest), its ``.envelope.json`` (copied from beside the checkpoint, else the one
    the checkpoint carries, else measured by flying the agent: ``measure`` gives the conditions,
    default the nominal scenario on the paper's trajectory, seed 0, as the shipped envelopes were) and
    its weights data ``default_agent.pt.actor.json``; ``generated`` (default generated/) is rendered
    with the default parameters.  All or nothing: every check before the first write, and a failed
    write puts back every file already replaced.
    """
    checkpoint = Path(checkpoint)
    if data_dir is None and generated is None and generated_is_shipped():
        raise ExportError("--ship replaces the shipped agent of a quadgen source checkout (quadgen/data and "
                          "generated/, committed together); this quadgen is an installed package: export the "
                          "agent's C set with --out DIR instead")
    data_dir = Path(data_dir) if data_dir is not None else DATA
    generated = Path(generated) if generated is not None else generated_dir()
    target = data_dir / SHIPPED_NAME
    if not checkpoint.is_file():
        raise ExportError(f"checkpoint not found: {checkpoint}")
    # -- every check before the first write, on the bytes that will be shipped
    raw = checkpoint.read_bytes()
    data = _read(checkpoint, require_digest=True)
    network, kind = _network(data, checkpoint)
    env, record = _envelope(checkpoint, data)
    src_env = envelope_path(checkpoint)
    measured: dict[str, Any] | None = None
    if record is None:
        randomize = _trained_randomize(data)
        if randomize and measure is None:
            # A domain-randomised agent: the envelope of the distribution it was trained on.
            measured = measure_envelope_randomized(network, randomize, kind)
        else:
            conditions = {"scenario": "nominal", "trajectory": "paper", "seeds": (0,), **(measure or {})}
            if kind != PAPER_OBSERVATION:
                conditions["observation"] = kind
            measured = measure_envelope(network, **conditions)
        env = envelope_arrays(measured)
    arrays = check_arrays({**network, **env})
    source = repo_relative(target)
    files = render_all(load_params(), ActorWeights(arrays, source, observation=kind))
    check_output_dir(data_dir)
    check_output_dir(generated)
    if hashlib.sha256(raw).hexdigest() != sha256_file(checkpoint):
        raise ExportError(f"checkpoint {checkpoint} changed while it was checked: ship it again")
    # -- writes: checkpoint, envelope, then the weights that record both hashes, then generated/
    result = ShipResult(target, actor_weights.weights_path(target), envelope_path(target), measured is not None,
                        envelope_randomized=measured is not None and "randomize" in measured.get("measured_in", {}))
    with Rollback([target, envelope_path(target), result.weights, *(generated / rel for rel in files)]):
        if not _same_file(checkpoint, target):
            write_bytes(target, raw)
            result.copied.append(target)
        if measured is not None:
            save_envelope(target, measured)
        elif not src_env.is_file():  # the envelope the checkpoint carries
            write_text(envelope_path(target), envelope_json(record or {}))
            result.copied.append(envelope_path(target))
        elif not _same_file(src_env, envelope_path(target)):
            copy_file(src_env, envelope_path(target))
            result.copied.append(envelope_path(target))
        write_text(result.weights, actor_weights.dumps(actor_weights.of_checkpoint(arrays, target, source, kind)))
        result.generated_changed = write(files, generated)
    return result


def seal(checkpoint: Path, out: Path) -> Path:
    """Write ``out``: ``checkpoint`` with the digest of its tensors and the envelope beside it (or the
    one it carries) sealed in, the envelope file written beside ``out`` too.  For a checkpoint written
    before the digest: it is read through the same checks as every checkpoint (its archive, its
    actor's weights finite and plausible, the deployed network, its envelope), and its tensors are
    written as they were read.  ``out`` may be ``checkpoint`` itself."""
    checkpoint, out = Path(checkpoint), Path(out)
    if not checkpoint.is_file():
        raise ExportError(f"checkpoint not found: {checkpoint}")
    data = _read(checkpoint)
    _network(data, checkpoint)
    _, record = _envelope(checkpoint, data)
    check_output_dir(out.parent)
    paths = [out] if record is None else [out, envelope_path(out)]
    with Rollback(paths):
        try:
            seal_checkpoint(data, out, envelope=record)
        except CheckpointError as exc:
            raise ExportError(str(exc)) from None
        if record is not None:
            write_text(envelope_path(out), envelope_json(record))
    return out
