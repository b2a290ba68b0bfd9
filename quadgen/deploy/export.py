"""``quadgen export``'s work: the actor of a checkpoint, the deployable C set, the shipped agent.

- :func:`load_actor_arrays`: ``Actor.export_arrays()`` of a checkpoint (default: the agent shipped
  for a scenario, quadgen.rl.shipped) with the training envelope stored beside it.
- :func:`export_set`: the complete deployable C set for that actor (controller, autopilot, actor and
  their headers, :data:`quadgen.codegen.render.FLIGHT_FILES`) and its weights data file, rendered by
  code generation and written atomically into a folder (default ``build/export``), never into
  ``generated/``: the committed tree stays what ``make codegen`` gives.
- :func:`ship_agent`: replace the shipped default agent: the checkpoint and its envelope copied to
  ``quadgen/data/default_agent.pt(.envelope.json)``, its weights data written beside them, and
  ``generated/`` rendered again, so that ``quadgen codegen --check`` passes afterwards.

Every check comes before the first write (the checkpoint loads and fits the deployed network, the
envelope is valid, everything renders, every output folder is writable) and every file is written
through :mod:`quadgen.io.atomic`.  Between two files a crash leaves a state that ``codegen --check``
names (the weights file records the hashes of the checkpoint and envelope it belongs to), and
running the same command again completes it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadgen.codegen import actor_weights
from quadgen.codegen.actor_arrays import ActorArraysError, check_arrays
from quadgen.codegen.actor_weights import PAPER_OBSERVATION, ActorWeights, WeightsError
from quadgen.codegen.paths import DATA, generated_dir, generated_is_shipped, is_inside, repo_relative
from quadgen.codegen.render import render_all, render_flight
from quadgen.codegen.writer import write
from quadgen.deploy.actor_export import write_files
from quadgen.deploy.envelope import (
    envelope_arrays,
    envelope_path,
    load_envelope,
    measure_envelope,
    measure_envelope_randomized,
    save_envelope,
)
from quadgen.io.atomic import copy_file, write_text
from quadgen.io.outputs import check_output_dir
from quadgen.model.params import Params, load_params
from quadgen.rl.checkpoint import CheckpointError, load_actor, load_checkpoint
from quadgen.rl.shipped import shipped_agent

__all__ = ["DEFAULT_OUT", "EXPORT_WEIGHTS", "CheckpointActor", "ExportError", "ShipResult", "checkpoint_actor",
           "export_set", "load_actor_arrays", "load_network", "ship_agent"]

#: Where ``quadgen export`` writes without ``--out`` (relative to the working folder).
DEFAULT_OUT = Path("build") / "export"
#: The weights data file written next to an exported C set.
EXPORT_WEIGHTS = "quadgen_actor.json"
#: The name of the shipped default agent in quadgen/data.
SHIPPED_NAME = "default_agent.pt"


class ExportError(RuntimeError):
    """The actor cannot be loaded, rendered or written; the message says what and where."""


def load_network(checkpoint: Path) -> tuple[dict[str, np.ndarray], str]:
    """The actor arrays of a checkpoint (without its envelope), checked against the deployed network,
    and the observation kind it was trained on."""
    try:
        actor = load_actor(checkpoint)
        arrays = actor.export_arrays()
        kind = str(getattr(actor, "observation", PAPER_OBSERVATION))
        return {k: v for k, v in check_arrays(arrays).items() if k in arrays}, kind
    except CheckpointError as exc:
        raise ExportError(str(exc)) from None
    except ActorArraysError as exc:
        raise ExportError(f"checkpoint {checkpoint}: actor does not fit the deployed 12-128-128-5 network: {exc}") \
            from None


def _trained_randomize(checkpoint: Path) -> dict[str, Any]:
    """The ``[randomize]`` table the checkpoint was trained with ({} for none or an older checkpoint)."""
    try:
        data = load_checkpoint(checkpoint)
    except CheckpointError as exc:
        raise ExportError(str(exc)) from None
    table = (data.get("config") or {}).get("randomize") or {}
    return dict(table) if isinstance(table, Mapping) else {}


def _envelope(checkpoint: Path, observation: str) -> dict[str, np.ndarray]:
    """The envelope arrays stored beside ``checkpoint`` (empty without one), which must be measured
    on the actor's observation kind."""
    path = envelope_path(checkpoint)
    try:
        arrays = load_envelope(checkpoint)
        kind = json.loads(path.read_text()).get("observation_kind", PAPER_OBSERVATION) if arrays else observation
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ExportError(f"training envelope {path} cannot be read: {exc}") from None
    if kind != observation:
        raise ExportError(f"training envelope {path} was measured on the {kind!r} observation, the actor "
                          f"flies on {observation!r}")
    return arrays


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
    network, kind = load_network(path)
    try:
        arrays = check_arrays({**network, **_envelope(path, kind)})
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

    ``data_dir`` (default quadgen/data) receives ``default_agent.pt``, its ``.envelope.json`` (copied
    from beside the checkpoint, or, where there is none, measured by flying the agent: ``measure``
    gives the conditions, default the nominal scenario on the paper's trajectory, seed 0, as the
    shipped envelopes were) and its weights data ``default_agent.pt.actor.json``; ``generated``
    (default generated/) is rendered with the default parameters.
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
    # -- every check before the first write
    network, kind = load_network(checkpoint)
    src_env = envelope_path(checkpoint)
    measured: dict[str, Any] | None = None
    if src_env.is_file():
        env = _envelope(checkpoint, kind)
    else:
        randomize = _trained_randomize(checkpoint)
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
    # -- writes: checkpoint, envelope, then the weights that record both hashes, then generated/
    result = ShipResult(target, actor_weights.weights_path(target), envelope_path(target), measured is not None,
                        envelope_randomized=measured is not None and "randomize" in measured.get("measured_in", {}))
    if not _same_file(checkpoint, target):
        copy_file(checkpoint, target)
        result.copied.append(target)
    if measured is not None:
        save_envelope(target, measured)
    elif not _same_file(src_env, envelope_path(target)):
        copy_file(src_env, envelope_path(target))
        result.copied.append(envelope_path(target))
    write_text(result.weights, actor_weights.dumps(actor_weights.of_checkpoint(arrays, target, source, kind)))
    result.generated_changed = write(files, generated)
    return result
