"""`quadgen export [CHECKPOINT] [--scenario S] [--out generated/c]`: bake a trained actor into flight C.

Loads the actor of a quadgen.rl training checkpoint (`quadgen.rl.checkpoint.load_actor`), takes its
`Actor.export_arrays()` and writes `quadgen_actor.h` / `quadgen_actor.c` (quadgen.deploy.actor_export)
into the output folder, each file through `quadgen.io.atomic` (a temporary name and an atomic
rename), so a failed export never leaves a half-written actor next to the controller.  Without
CHECKPOINT the agent shipped for the scenario is exported (`quadgen/data/agent_<scenario>.pt` where
there is one, else `quadgen/data/default_agent.pt`: the same rule as `evaluate` and `sitl`).  A
missing or corrupt checkpoint, or an output that cannot be written, is one clear error line and exit
status 2, before anything is written.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from quadgen.deploy import actor_export as ax
from quadgen.io.atomic import atomic_open
from quadgen.rl.shipped import DEFAULT_AGENT, shipped, shipped_agent

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = Path("generated") / "c"
__all__ = ["DEFAULT_AGENT", "DEFAULT_OUT", "ExportError", "describe_source", "export_actor", "export_main",
           "load_actor_arrays", "shipped_agent"]


class ExportError(RuntimeError):
    """The actor cannot be loaded or written; the message says what and where."""


def describe_source(path: Path) -> str:
    """The checkpoint as it is named in generated files: relative to the repository when inside it
    (no machine-specific absolute path), else only its file name."""
    p = Path(path).resolve()
    try:
        return p.relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return p.name


def load_actor_arrays(checkpoint: Path | str | None = None,
                      scenario: str = "nominal") -> tuple[dict[str, np.ndarray], str]:
    """`Actor.export_arrays()` of a checkpoint (default: the agent shipped for ``scenario``, see
    :func:`quadgen.rl.shipped.shipped_agent`) and its source name."""
    from quadgen.rl.checkpoint import CheckpointError, load_actor

    path = Path(checkpoint) if checkpoint is not None else (shipped(f"agent_{scenario}.pt") or DEFAULT_AGENT)
    if checkpoint is None and not path.is_file():
        raise ExportError(
            f"no default agent shipped at {describe_source(path)}: pass a checkpoint "
            "(e.g. runs/<name>/last.pt from `quadgen train`)")
    try:
        actor = load_actor(path)
    except CheckpointError as exc:
        raise ExportError(str(exc)) from None
    from quadgen.deploy.envelope import load_envelope

    # The training envelope stored beside the checkpoint (the run-time guard's), when there is one.
    arrays = {**actor.export_arrays(), **load_envelope(path)}
    try:
        arrays = ax.check_arrays(arrays)
    except (KeyError, ValueError) as exc:
        raise ExportError(f"checkpoint {path}: actor does not fit the deployed 12-128-128-5 network: {exc}") \
            from None
    return arrays, describe_source(path)


def _write_atomic(path: Path, text: str) -> None:
    with atomic_open(path, "w") as f:
        f.write(text)
        os.fchmod(f.fileno(), 0o644)


def export_actor(arrays: Mapping[str, np.ndarray], out_dir: Path, source: str) -> dict[str, Path]:
    """Render the actor C for `arrays` and write it into `out_dir` atomically (both files rendered
    before either is written); returns {file name: path}."""
    files = ax.render_actor_c(arrays, source)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, text in files.items():
        path = out_dir / name
        if not path.exists() or path.read_text() != text:
            _write_atomic(path, text)
        paths[name] = path
    return paths


def export_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `quadgen export`; returns the exit status (2 for a bad checkpoint or output)."""
    from quadgen.io.outputs import check_output_dir
    from quadgen.sim.scenarios import ScenarioError, get_scenario, scenario_names

    p = argparse.ArgumentParser(
        prog="quadgen export",
        description="Bake a trained actor into flight C: quadgen_actor.h and quadgen_actor.c with the weights as "
                    "const float arrays, written atomically into the output folder.")
    p.add_argument("checkpoint", nargs="?", type=Path, default=None,
                   help="quadgen.rl checkpoint (default: the agent shipped for --scenario, "
                        "quadgen/data/agent_<scenario>.pt, else quadgen/data/default_agent.pt)")
    p.add_argument("--scenario", default="nominal",
                   help=f"which shipped agent to export without CHECKPOINT: {', '.join(scenario_names())} "
                        "or a scenario TOML file "
                        "(default nominal)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: generated/c)")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        arrays, source = load_actor_arrays(args.checkpoint, get_scenario(args.scenario).name)
        check_output_dir(args.out)
        paths = export_actor(arrays, args.out, source)
    except (ExportError, ScenarioError) as exc:
        print(f"quadgen export: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"quadgen export: error: cannot write {args.out}: {exc.strerror or exc}"
              if not str(exc).startswith("cannot write") else f"quadgen export: error: {exc}", file=sys.stderr)
        return 2
    print(f"quadgen export: actor from {source} ({ax.num_params(arrays)} parameters) -> "
          + ", ".join(str(p) for p in paths.values()))
    return 0


if __name__ == "__main__":
    sys.exit(export_main())
