"""The `quadgen` command line: one entry per tool, each a thin wrapper over the library."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
from collections.abc import Callable, Iterator, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from quadgen.io import jsonout
from quadgen.io.inputs import error_line, raise_usage_error, seed
from quadgen.io.outputs import check_output_dir
from quadgen.model import build, load_params
from quadgen.model.selfcheck import record, report
from quadgen.sim.conditions.cli_options import add_params_option, add_scenario_option
from quadgen.sim.conditions.params_record import params_note
from quadgen.sim.conditions.scenarios import get_scenario


def _selfcheck(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="quadgen selfcheck",
        description="Model self-check: the hover trim (motor thrusts, PWM) and the closed-loop attitude poles with "
                    "the manual gains.")
    add_params_option(parser)
    parser.add_argument("--json", action="store_true",
                        help="print one strict JSON object (the trim, the poles with |z|, stable) instead of the text")
    args = parser.parse_args(argv)
    params = load_params(args.params)
    note = params_note(params)
    if note:
        print(note, file=sys.stderr)
    model = build(params)
    print(jsonout.dumps(record(model, params)) if args.json else report(model, params))
    return 0


def _command(module: str, function: str) -> Callable[[Sequence[str]], int]:
    """The entry ``function`` of the command-line module ``module``, imported when the command runs.

    Each command imports what it needs (torch, Ray, cvxpy, ...) and no more: ``quadgen codegen`` or
    ``quadgen --version`` do not pay for the others.  ``module`` and ``function`` are kept on the
    entry (tests/test_layers.py checks them against the layer order).
    """

    def entry(argv: Sequence[str]) -> int:
        return getattr(importlib.import_module(module), function)(list(argv))

    entry.module, entry.function = module, function  # type: ignore[attr-defined]
    entry.__doc__ = f"`{module}.{function}`, imported when the command runs."
    return entry


_codegen = _command("quadgen.codegen.__main__", "main")
_simulate = _command("quadgen.sim.simulate_cli", "simulate_main")
_linearize = _command("quadgen.analysis.linear_cli", "linearize_main")
_certify = _command("quadgen.analysis.linear_cli", "certify_main")
_optimize_gains = _command("quadgen.tuning.optimize_gains_cli", "optimize_gains_main")
_train = _command("quadgen.rl.train_cli", "train_main")
_evaluate = _command("quadgen.rl.evaluate_cli", "evaluate_main")
_sweep = _command("quadgen.sweep.sweep_cli", "sweep_main")
_export = _command("quadgen.deploy.export_cli", "export_main")
_sitl = _command("quadgen.deploy.sitl_cli", "sitl_main")
_log = _command("quadgen.logs.log_cli", "log_main")
_replay = _command("quadgen.logs.replay_cli", "replay_main")
_identify = _command("quadgen.logs.identify_cli", "identify_main")
_robustness = _command("quadgen.robustness.robustness_cli", "robustness_main")
_px4 = _command("quadgen.px4.px4_cli", "px4_main")
_vehicle = _command("quadgen.vehicle.vehicle_cli", "vehicle_main")


def _run(argv: Sequence[str]) -> int:
    """The default end-to-end job of `make run`: self-check, one manual-gain flight with its figures,
    then the paper's table for the agent shipped for the scenario (manual vs static optimum vs RL)."""
    parser = argparse.ArgumentParser(
        prog="quadgen run",
        description="The default end-to-end job (what `make run` does): quadgen selfcheck, quadgen simulate "
                    "(manual gains, figures in DIR/simulate) and quadgen evaluate (the paper's table and "
                    "figures 6-7 in DIR/evaluate) on one scenario.")
    add_scenario_option(parser, note="both flights fly it")
    parser.add_argument("--seed", type=seed, default=0, help="disturbance seed of both flights (default 0)")
    parser.add_argument("--out", type=Path, default=Path("out"), metavar="DIR",
                        help="folder for the results: DIR/simulate and DIR/evaluate (default out)")
    args = parser.parse_args(argv)
    get_scenario(args.scenario)
    check_output_dir(args.out)
    common = ["--scenario", args.scenario, "--seed", str(args.seed)]
    rc = _selfcheck([])
    print()
    rc = rc or _simulate([*common, "--out", str(args.out / "simulate")])
    print()
    return rc or _evaluate([*common, "--out", str(args.out / "evaluate")])


COMMANDS: dict[str, tuple[Callable[[Sequence[str]], int], str]] = {
    "selfcheck": (_selfcheck, "model self-check: hover trim and closed-loop attitude poles"),
    "codegen": (_codegen, "regenerate generated/ from the symbolic model"),
    "simulate": (_simulate, "fly one task: metrics, time series, figures"),
    "train": (_train, "train the DDPG gain-tuning agent (paper settings)"),
    "evaluate": (_evaluate, "the paper's table and figures: manual vs static vs RL-tuned"),
    "sweep": (_sweep, "seeds x scenarios x configs (or a search) of train + evaluate on Ray Tune"),
    "export": (_export, "render the deployable flight C for an agent (--ship: make it the shipped agent)"),
    "sitl": (_sitl, "fly the compiled C autopilot (controller + actor) against the Python plant"),
    "optimize-gains": (_optimize_gains, "best static inner-loop gains in the agent's box (CMA-ES)"),
    "linearize": (_linearize, "closed-loop linearisation at a trim point (python-control)"),
    "certify": (_certify, "stability certificate over the whole action box"),
    "log": (_log, "the paper's metrics and figures on a PX4 flight log (ULog)"),
    "replay": (_replay, "fly a flight log's reference through the simulator: log vs simulation"),
    "identify": (_identify, "fit hover thrust, motor lag, inertias and drag of the plant to a flight log"),
    "robustness": (_robustness, "conditions x trajectories x vehicle mismatch: manual vs static vs an agent"),
    "px4": (_px4, "build the PX4 module into a PX4 v1.14 tree; fly it and stock PX4 in SITL + SIH, side by side"),
    "vehicle": (_vehicle, "your vehicle from its flight log: the vehicle file and the PX4 parameters that fly it"),
    "run": (_run, "the default end-to-end job (what `make run` does)"),
}


def _version() -> str:
    try:
        return version("quadgen")
    except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
        return "unknown (not installed)"


USAGE = "usage: quadgen [--version] COMMAND [options]"


@contextlib.contextmanager
def _usage_errors_as_input_errors() -> Iterator[None]:
    """While a command runs, argparse's errors (an unknown option, a bad value, a missing argument) raise
    :class:`~quadgen.io.inputs.InputError`, which :func:`main` prints as the one line of every user
    error, instead of argparse's usage lines and ``PROG: error: ...``.  Every command's parser is an
    ``argparse.ArgumentParser``, so this one hook covers them all; it is undone when the command returns."""
    real = argparse.ArgumentParser.error
    argparse.ArgumentParser.error = raise_usage_error  # type: ignore[assignment]
    try:
        yield
    finally:
        argparse.ArgumentParser.error = real  # type: ignore[method-assign]


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch `quadgen COMMAND ...`; errors in user input exit with status 2 and one line
    ``quadgen COMMAND: error: ...`` (:func:`quadgen.io.inputs.error_line`), Ctrl-C with status 130
    (after the command saved what it could)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-V", "--version"):
        print(f"quadgen {_version()}")
        return 0
    if not argv:
        print(f"{USAGE}\n{error_line('quadgen', 'no command given; `quadgen --help` lists the commands')}",
              file=sys.stderr)
        return 2
    if argv[0] in ("-h", "--help"):
        print(f"{USAGE}\n\n`quadgen COMMAND --help` describes each command.\n\ncommands:")
        for name, (_, text) in COMMANDS.items():
            print(f"  {name:16s} {text}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(error_line("quadgen", f"unknown command {name!r}; valid commands: {', '.join(COMMANDS)}"),
              file=sys.stderr)
        return 2
    prog = f"quadgen {name}"
    try:
        with _usage_errors_as_input_errors():
            return COMMANDS[name][0](rest)
    except _user_errors() as exc:
        print(error_line(prog, exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a file the command could not read or write: the system's reason, one line
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(error_line(prog, f"{where}{exc.strerror or exc}"), file=sys.stderr)
        return 2


#: Exceptions that mean bad user input (a file, a name, a value), reported in one line: module, class.
USER_ERRORS: tuple[tuple[str, str], ...] = (
    ("quadgen.model.params", "ParamsError"), ("quadgen.sim.conditions.scenarios", "ScenarioError"),
    ("quadgen.sim.reference.trajectory_base", "TrajectoryError"), ("quadgen.sim.engine.backend", "BackendError"),
    ("quadgen.io.inputs", "InputError"), ("quadgen.io.atomic", "OutputError"), ("quadgen.logs.errors", "LogError"),
    ("quadgen.rl.checkpoint", "CheckpointError"), ("quadgen.rl.config", "ConfigError"),
    ("quadgen.sim.conditions.changes", "ConditionError"),
)


def _user_errors() -> tuple[type[BaseException], ...]:
    """The classes of :data:`USER_ERRORS` whose modules the command imported (an exception can only
    come from a module that was imported, so nothing is imported here)."""
    return tuple(getattr(sys.modules[module], name) for module, name in USER_ERRORS if module in sys.modules)


if __name__ == "__main__":
    sys.exit(main())
