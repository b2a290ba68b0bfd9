"""Files shipped in ``quadgen/data``: the default agents and static-optimum gains per scenario.

One rule for every command that flies an agent without being given one (``evaluate``, ``sitl``,
``export``, the robustness matrix) and for the actor baked into ``generated/c``: the one shipped
default agent, ``quadgen/data/default_agent.pt``, robust-trained for every scenario
(docs/robustness.md).  Per-scenario agents (``agent_outdoor.pt``) remain as extras, flown only when
their path is given.  Both are sealed checkpoints: they carry the digest of their tensors and the
envelope beside them (quadgen.rl.checkpoint), so every command that flies them verifies them first.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from quadgen.data import artefacts

__all__ = ["DEFAULT_AGENT", "shipped", "shipped_agent", "shipped_static"]

#: The shipped nominal agent (a quadgen.rl checkpoint holding the actor; its name: quadgen/data/artefacts.py).
DEFAULT_AGENT = artefacts.shipped_path(artefacts.DEFAULT_AGENT)


def shipped(name: str) -> Path | None:
    """A file shipped in quadgen/data, or None."""
    path = Path(str(resources.files("quadgen.data").joinpath(name)))
    return path if path.is_file() else None


def _key(scenario: object) -> str:
    return str(getattr(scenario, "name", scenario)).strip().lower()


def shipped_agent(scenario: object = "nominal") -> Path:
    """The agent flown for ``scenario`` (a name or a ScenarioConfig): the one default agent, whatever the
    scenario (the argument stays so callers state what they fly)."""
    del scenario
    return DEFAULT_AGENT


def shipped_static(scenario: object = "nominal") -> Path | None:
    """The static-optimum gains shipped for ``scenario`` (``static_<scenario>.toml``), or None."""
    return shipped(artefacts.static_set(_key(scenario)))
