"""``quadgen export [CHECKPOINT] [--scenario S] [--params P] [--out DIR | --ship | --seal OUT]``: the deployable C.

Without ``--ship``: renders the complete deployable C set for the actor of CHECKPOINT (default: the
agent shipped for the scenario, as ``evaluate`` and ``sitl``) into DIR (default ``build/export``):
``quadgen_controller``, ``quadgen_autopilot`` and ``quadgen_actor`` ``.h``/``.c`` and the actor's
weights data ``quadgen_actor.json``.  ``generated/`` is never written, so ``quadgen codegen --check``
still passes; the PX4 module builds the set with ``-DQUADGEN_GENERATED_DIR=DIR``.

With ``--ship``: CHECKPOINT (required) becomes the shipped default agent: it and its envelope are
copied into quadgen/data, its weights data written beside them and ``generated/`` rendered again
(quadgen.deploy.export.ship_agent), all or nothing; only a checkpoint that carries the digest of its
tensors is shipped.

With ``--seal OUT``: a copy of CHECKPOINT (one written before checkpoints carried a digest) with its
digest and envelope sealed in (quadgen.deploy.export.seal), which ``--ship`` then takes.

Every checkpoint is verified as it is read (quadgen.rl.checkpoint).  Bad input is one line and exit
status 2, before anything is written.  Details in docs/cli.md and docs/codegen.md.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from quadgen.codegen.actor_arrays import num_params
from quadgen.codegen.actor_weights import WeightsError
from quadgen.codegen.paths import repo_relative
from quadgen.data.artefacts import DEFAULT_AGENT, shown
from quadgen.deploy.envelope import envelope_path
from quadgen.deploy.export import DEFAULT_OUT, ExportError, checkpoint_actor, export_set, seal, ship_agent
from quadgen.io.atomic import OutputError
from quadgen.model.params import ParamsError, load_params
from quadgen.rl.checkpoint import CheckpointError
from quadgen.sim.conditions.cli_options import add_params_option, add_scenario_option
from quadgen.sim.conditions.scenarios import ScenarioError, get_scenario


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="quadgen export",
        description="Render the deployable flight C (controller, autopilot and the actor of a checkpoint, with "
                    "headers and the actor's weights data) into a folder; with --ship make the checkpoint the "
                    "shipped default agent and render generated/ from it. Every file is written atomically.")
    p.add_argument("checkpoint", nargs="?", type=Path, default=None,
                   help="quadgen.rl checkpoint (default: the agent shipped for --scenario, "
                        f"quadgen/data/agent_<scenario>.pt, else {shown(DEFAULT_AGENT)}; --ship needs it)")
    add_scenario_option(p, default=None, note="without CHECKPOINT: the one whose shipped agent is exported")
    add_params_option(p, note="the vehicle the C is rendered for")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", type=Path, default=None,
                       help=f"output folder (default: {DEFAULT_OUT.as_posix()}; never generated/)")
    where.add_argument("--ship", action="store_true",
                       help=f"replace the shipped default agent ({shown(DEFAULT_AGENT)}, its envelope and "
                            "actor weights) by CHECKPOINT and render generated/ from it; all or nothing, and only "
                            "a checkpoint that carries the digest of its tensors")
    where.add_argument("--seal", type=Path, default=None, metavar="OUT",
                       help="write OUT: CHECKPOINT (e.g. one written before checkpoints carried a digest) with the "
                            "digest of its tensors and its envelope sealed in, after the checks every checkpoint "
                            "passes (its archive, its actor's weights finite and plausible); OUT may be CHECKPOINT")
    return p


def _ship(args: argparse.Namespace) -> int:
    if args.checkpoint is None:
        raise ExportError("--ship replaces the shipped agent: name the checkpoint to ship "
                          "(e.g. quadgen export runs/<name>/best.pt --ship)")
    if args.scenario is not None or args.params is not None:
        raise ExportError("--ship renders generated/ for the default parameters and ships the nominal agent: "
                          "--scenario and --params do not apply")
    res = ship_agent(args.checkpoint)
    if res.envelope_measured:
        where = ("over the randomised conditions it was trained on" if res.envelope_randomized
                 else "(nominal, paper trajectory, seed 0)")
        print(f"quadgen export: no envelope beside {args.checkpoint}: measured one by flying the agent "
              f"{where} -> {repo_relative(res.envelope)}", file=sys.stderr)
    print(f"quadgen export: shipped {args.checkpoint} as {repo_relative(res.checkpoint)}; actor weights "
          f"{repo_relative(res.weights)}; generated/: {len(res.generated_changed)} file(s) changed")
    for rel in res.generated_changed:
        print(f"  wrote {rel}")
    print("commit quadgen/data and generated/ together; `quadgen codegen --check` passes")
    return 0


def _seal(args: argparse.Namespace) -> int:
    if args.checkpoint is None:
        raise ExportError("--seal writes a sealed copy of a checkpoint: name it (quadgen export OLD.pt --seal NEW.pt)")
    if args.scenario is not None or args.params is not None:
        raise ExportError("--seal copies the checkpoint: --scenario and --params do not apply")
    out = seal(args.checkpoint, args.seal)
    print(f"quadgen export: sealed {args.checkpoint} -> {out} (the digest of its tensors"
          f"{' and its envelope' if envelope_path(out).is_file() else ''} sealed in; ship it with "
          f"quadgen export {out} --ship)")
    return 0


def _export(args: argparse.Namespace) -> int:
    scenario = get_scenario(args.scenario or "nominal").name
    actor = checkpoint_actor(args.checkpoint, scenario)
    params = load_params(args.params) if args.params is not None else None
    out = args.out if args.out is not None else DEFAULT_OUT
    paths = export_set(actor, out, params)
    print(f"quadgen export: actor from {actor.source} ({num_params(actor.arrays)} parameters, "
          f"{actor.observation} observation) -> {out}: " + ", ".join(paths))
    return 0


def export_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``quadgen export``; returns the exit status (2 for bad input or an unwritable output)."""
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        if args.ship:
            return _ship(args)
        return _seal(args) if args.seal is not None else _export(args)
    except (ExportError, ScenarioError, ParamsError, WeightsError, OutputError, CheckpointError) as exc:
        print(f"quadgen export: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the file's name where the system gives one, then its reason (or the message)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"quadgen export: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(export_main())
