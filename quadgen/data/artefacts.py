"""The files shipped in ``quadgen/data`` that the code refers to: the one registry of their names.

Every module that opens a shipped file, or names one in a help text or a message, takes the name from
here (docs/architecture.md, "Registries"); ``tests/test_registries.py`` checks that the registry and the
folder agree and that no other module writes a shipped name by hand.

- the agents: :data:`DEFAULT_AGENT`, the one agent every command flies without being given one
  (``evaluate``, ``sitl``, ``export``, the robustness matrix) and whose actor ``make codegen`` bakes
  into generated/c, and the extras :data:`OUTDOOR_AGENT` and :data:`CHANGES_AGENT`, flown only when their
  path is given; each is a
  sealed checkpoint with its training envelope beside it (:data:`ENVELOPE_SUFFIX`), and the default
  agent's actor weights are there too (:data:`WEIGHTS_SUFFIX`, what codegen reads without torch);
- the static-optimum gain sets ``static_<name>.toml`` (:func:`static_set`): per scenario, and
  ``matrix``, the best single set for the robustness matrix;
- the parameter files: the paper's vehicle and task (:data:`DEFAULT_PARAMS`), the training defaults
  (:data:`DEFAULT_TRAIN`), the softer attitude gains the PX4 studies fly (:data:`GAINS_PX4`);
- the PX4 studies' matrices: the comparison (:data:`PX4_MATRIX`) and the faults (:data:`PX4_FAULTS`);
- the folders read by name (:data:`FOLDERS`): the scenario files and the named controllers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

__all__ = ["CHANGES_AGENT", "CONDITIONS", "CONTROLLERS", "DATA_DIR", "DEFAULT_AGENT", "DEFAULT_PARAMS", "DEFAULT_TRAIN",
           "ENVELOPE_SUFFIX", "FOLDERS", "GAINS_PX4", "OUTDOOR_AGENT", "PX4_FAULTS", "PX4_MATRIX", "SCENARIOS",
           "SHIPPED", "STATIC_SETS", "WEIGHTS_SUFFIX", "shipped_path", "shown", "static_set"]

#: The folder of the shipped files (inside the package, in a checkout and installed alike).
DATA_DIR: Final[Path] = Path(__file__).resolve().parent
#: What follows a checkpoint's file name in the name of its training envelope (quadgen/deploy/envelope.py)
#: and of its actor's weights data (quadgen/codegen/actor_weights.py), beside it.
ENVELOPE_SUFFIX: Final = ".envelope.json"
WEIGHTS_SUFFIX: Final = ".actor.json"

DEFAULT_AGENT: Final = "default_agent.pt"
OUTDOOR_AGENT: Final = "agent_outdoor.pt"
CHANGES_AGENT: Final = "agent_changes.pt"
DEFAULT_PARAMS: Final = "default_params.toml"
DEFAULT_TRAIN: Final = "default_train.toml"
GAINS_PX4: Final = "gains_px4.toml"
PX4_MATRIX: Final = "px4_matrix.toml"
PX4_FAULTS: Final = "px4_faults.toml"
#: The static gain sets shipped (``static_<name>.toml``): per scenario, and the robustness matrix's.
STATIC_SETS: Final[tuple[str, ...]] = ("matrix", "nominal", "outdoor")


def static_set(name: str) -> str:
    """The file name of the static-optimum gain set ``name`` (a scenario name, or ``matrix``)."""
    return f"static_{name}.toml"


#: Every file shipped in quadgen/data outside :data:`FOLDERS`, by name (relative to :data:`DATA_DIR`),
#: with what it is.
SHIPPED: Final[dict[str, str]] = {
    DEFAULT_AGENT: "the default agent, robust-trained for every scenario (a sealed quadgen.rl checkpoint)",
    DEFAULT_AGENT + ENVELOPE_SUFFIX: "the default agent's training envelope (the run-time guard's box)",
    DEFAULT_AGENT + WEIGHTS_SUFFIX: "the default agent's actor weights, what codegen bakes into generated/c",
    OUTDOOR_AGENT: "the agent trained outdoors (an extra, flown when its path is given)",
    OUTDOOR_AGENT + ENVELOPE_SUFFIX: "its training envelope",
    CHANGES_AGENT: "the agent trained on conditions that change in flight, with the history observation (an "
                   "extra, flown when its path is given; docs/adaptation.md)",
    CHANGES_AGENT + ENVELOPE_SUFFIX: "its training envelope",
    **{static_set(name): f"static-optimum gains ({name})" for name in STATIC_SETS},
    DEFAULT_PARAMS: "the paper's vehicle, controller and task (every parameter file overrides a subset)",
    DEFAULT_TRAIN: "the training defaults (DDPG, table 5)",
    GAINS_PX4: "the manual attitude gains with a softer altitude loop, for the PX4 studies",
    PX4_MATRIX: "the PX4 SITL comparison matrix (quadgen px4 --matrix)",
    PX4_FAULTS: "the PX4 fault matrix (quadgen px4 faults)",
}
SCENARIOS: Final = "scenarios"
CONTROLLERS: Final = "controllers"
CONDITIONS: Final = "conditions"
#: Folders of files looked up by name: the scenario TOMLs (with order.txt) and the named controllers.
FOLDERS: Final[dict[str, str]] = {
    SCENARIOS: "the shipped disturbance scenarios (quadgen/sim/conditions/scenario_files.py)",
    CONTROLLERS: "the named controllers (quadgen/model/params.py, docs/controller.md)",
    CONDITIONS: "conditions that change during a flight (quadgen/sim/conditions/changes.py)",
}


def shipped_path(name: str) -> Path:
    """The path of the shipped file ``name`` (a key of :data:`SHIPPED`, or ``FOLDER/FILE`` of :data:`FOLDERS`,
    or a folder); KeyError for a name the registry does not hold."""
    if name not in SHIPPED and name.split("/")[0] not in FOLDERS:
        raise KeyError(f"{name!r} is not a file shipped in quadgen/data")
    return DATA_DIR / name


def shown(name: str) -> str:
    """``name`` as help texts and messages name it: ``quadgen/data/NAME``."""
    return f"quadgen/data/{name}"
