"""Collect the registry once, print it per backend, render the jinja2 templates into a file map.

``render_all()`` returns ``{relative path: text}`` for every file of ``generated/``; ``render_flight()``
the deployable C set alone (controller, autopilot, actor, the PX4 module's flight-mode unit, its parameter
table and their headers) for any parameters and actor; ``generated/px4/module.yaml`` is the PX4 module's
parameter definitions (:mod:`quadgen.codegen.px4_module`).  Nothing here touches the disk (see
:mod:`quadgen.codegen.writer`) and nothing needs torch: the actor comes from its weights data
(:mod:`quadgen.codegen.actor_weights`).  Output is deterministic byte for byte: the registry and its IR
are walked in order, literals are shortest round-trip reprs, the manifest keeps insertion order, and no
time stamp or hash is printed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from quadgen.codegen import backends_c, backends_py
from quadgen.codegen.actor_arrays import random_actor_arrays
from quadgen.codegen.actor_c import render_actor_c
from quadgen.codegen.actor_weights import RANDOM_SOURCE, ActorWeights, shipped_weights
from quadgen.codegen.autopilot_c import render_autopilot_c
from quadgen.codegen.header import do_not_edit
from quadgen.codegen.ir import FunctionIR, lower
from quadgen.codegen.manifest import build_manifest, dumps
from quadgen.codegen.px4_module import HEADER_NAME as PX4_PARAMS_HEADER
from quadgen.codegen.px4_module import render_params_header, render_px4_module
from quadgen.codegen.templating import environment
from quadgen.model import build, load_params
from quadgen.model.params import Params

__all__ = ["FLIGHT_FILES", "MODES_SOURCE", "SOURCES", "TEMPLATES", "Collected", "collect", "default_actor",
           "environment", "render_all", "render_flight"]

#: The source of the flight-mode unit: PX4's rules for the reference in each mode (hand-written).
MODES_SOURCE = "the flight-mode rules of PX4's mc_pos_control and trajectory_setpoint (hand-written C)"

#: (template under templates/, output under generated/, context builder key)
TEMPLATES: tuple[tuple[str, str, str], ...] = (
    ("python/quadgen_sim.py.j2", "python/quadgen_sim.py", "python"),
    ("c/quadgen_controller.h.j2", "c/quadgen_controller.h", "target"),
    ("c/quadgen_controller.c.j2", "c/quadgen_controller.c", "target"),
    ("c/host/quadgen_host.h.j2", "c/host/quadgen_host.h", "host"),
    ("c/host/quadgen_host.c.j2", "c/host/quadgen_host.c", "host"),
    ("c/host/quadgen_target_shim.c.j2", "c/host/quadgen_target_shim.c", "target"),
    ("c/host/quadgen_flight.h.j2", "c/host/quadgen_flight.h", "host"),
    ("c/host/quadgen_flight.c.j2", "c/host/quadgen_flight.c", "host"),
    ("c/quadgen_modes.h.j2", "c/quadgen_modes.h", "target"),
    ("c/quadgen_modes.c.j2", "c/quadgen_modes.c", "target"),
    ("c/host/quadgen_modes_shim.c.j2", "c/host/quadgen_modes_shim.c", "target"),
)
#: The source named in the do-not-edit line of the templates whose content is not the model's: the PX4
#: module's flight-mode unit (hand-written C, one home in templates/, built by the module and SITL).
SOURCES: dict[str, str] = {
    "c/quadgen_modes.h.j2": MODES_SOURCE,
    "c/quadgen_modes.c.j2": MODES_SOURCE,
}
#: The deployable C set (what flies): file names, flat in one folder.
FLIGHT_FILES: tuple[str, ...] = ("quadgen_controller.h", "quadgen_controller.c", "quadgen_autopilot.h",
                                 "quadgen_autopilot.c", "quadgen_actor.h", "quadgen_actor.c",
                                 "quadgen_modes.h", "quadgen_modes.c", PX4_PARAMS_HEADER)


@dataclass(frozen=True)
class Collected:
    """The lowered registry (registry order) and its manifest."""

    irs: dict[str, FunctionIR]
    manifest: dict[str, Any]
    params: Params


def collect(params: Params | None = None) -> Collected:
    """Build the parametric registry and walk each function once into the IR."""
    params = params if params is not None else load_params()
    registry = build(params, parametric=True)
    irs = {name: lower(f) for name, f in registry.items()}
    return Collected(irs, build_manifest(irs, params), params)


def default_actor() -> ActorWeights:
    """The actor ``make codegen`` bakes: the shipped default agent's weights (checked against the
    checkpoint beside them), or a fixed-seed random actor where no agent is shipped."""
    weights = shipped_weights()
    return weights if weights is not None else ActorWeights(random_actor_arrays(0), RANDOM_SOURCE)


def _model_files(col: Collected, keys: tuple[str, ...]) -> dict[str, str]:
    builders = {
        "python": lambda: backends_py.context(col.irs, col.manifest),
        "host": lambda: backends_c.host_context(col.irs, col.manifest),
        "target": lambda: backends_c.target_context(col.irs, col.manifest),
    }
    contexts = {key: builders[key]() for key in keys}
    env = environment()
    files: dict[str, str] = {}
    for template, output, key in TEMPLATES:
        if key in contexts:
            header = do_not_edit(template, SOURCES[template]) if template in SOURCES else do_not_edit(template)
            ctx = dict(contexts[key], header=header, manifest=col.manifest)
            files[output] = env.get_template(template).render(**ctx)
    return files


def render_all(params: Params | None = None, actor: ActorWeights | None = None) -> dict[str, str]:
    """Every file of ``generated/``, by path relative to it (posix separators); the actor from
    ``actor`` (default: :func:`default_actor`)."""
    actor = actor if actor is not None else default_actor()
    col = collect(params)
    files: dict[str, str] = {"manifest.json": dumps(col.manifest)}
    files.update(_model_files(col, ("python", "host", "target")))
    files.update({f"c/{name}": text for name, text in sorted(render_actor_c(actor.arrays, actor.source).items())})
    autopilot = render_autopilot_c(col.params, actor.observation)
    files.update({f"c/{name}": text for name, text in sorted(autopilot.items())})
    files.update(render_px4_module())
    return files


def render_flight(params: Params | None = None, actor: ActorWeights | None = None) -> dict[str, str]:
    """The deployable C set (:data:`FLIGHT_FILES`) for ``params`` and ``actor``: what ``quadgen
    export`` writes and the PX4 module builds."""
    actor = actor if actor is not None else default_actor()
    col = collect(params)
    model = _model_files(col, ("target",))
    files = {name: model[f"c/{name}"] for name in ("quadgen_controller.h", "quadgen_controller.c",
                                                   "quadgen_modes.h", "quadgen_modes.c")}
    files.update(render_autopilot_c(col.params, actor.observation))
    files.update(render_actor_c(actor.arrays, actor.source))
    files[PX4_PARAMS_HEADER] = render_params_header()
    assert set(files) == set(FLIGHT_FILES)
    return {name: files[name] for name in FLIGHT_FILES}
