"""The `quadgen` command line: one entry per tool, each a thin wrapper over the library."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from quadgen.model.params import ParamsError


def _selfcheck(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="quadgen selfcheck",
        description="Model self-check: the hover trim (motor thrusts, PWM) and the closed-loop attitude poles with "
                    "the manual gains.")
    parser.add_argument("--params", metavar="FILE", help="parameter TOML overriding the defaults")
    args = parser.parse_args(argv)
    from quadgen.io.params_record import params_note
    from quadgen.model import build, load_params
    from quadgen.model.selfcheck import report

    params = load_params(args.params)
    note = params_note(params)
    if note:
        print(note, file=sys.stderr)
    print(report(build(params), params))
    return 0


def _codegen(argv: Sequence[str]) -> int:
    from quadgen.codegen.__main__ import main as codegen_main

    return codegen_main(list(argv))


def _simulate(argv: Sequence[str]) -> int:
    from quadgen.sim.simulate_cli import simulate_main

    return simulate_main(argv)


def _linearize(argv: Sequence[str]) -> int:
    from quadgen.analysis.linear_cli import linearize_main

    return linearize_main(argv)


def _certify(argv: Sequence[str]) -> int:
    from quadgen.analysis.linear_cli import certify_main

    return certify_main(argv)


def _optimize_gains(argv: Sequence[str]) -> int:
    from quadgen.analysis.optimize_gains import optimize_gains_main

    return optimize_gains_main(argv)


def _train(argv: Sequence[str]) -> int:
    from quadgen.rl.train_cli import train_main

    return train_main(argv)


def _evaluate(argv: Sequence[str]) -> int:
    from quadgen.rl.evaluate import evaluate_main

    return evaluate_main(argv)


def _sweep(argv: Sequence[str]) -> int:
    from quadgen.sweep.sweep_cli import sweep_main

    return sweep_main(argv)


def _export(argv: Sequence[str]) -> int:
    from quadgen.deploy.export_cli import export_main

    return export_main(argv)


def _sitl(argv: Sequence[str]) -> int:
    from quadgen.deploy.sitl import sitl_main

    return sitl_main(argv)


def _log(argv: Sequence[str]) -> int:
    from quadgen.logs.log_cli import log_main

    return log_main(argv)


def _replay(argv: Sequence[str]) -> int:
    from quadgen.logs.replay_cli import replay_main

    return replay_main(argv)


def _identify(argv: Sequence[str]) -> int:
    from quadgen.logs.identify_cli import identify_main

    return identify_main(argv)


def _robustness(argv: Sequence[str]) -> int:
    from quadgen.robustness.robustness_cli import robustness_main

    return robustness_main(argv)


def _run(argv: Sequence[str]) -> int:
    """The default end-to-end job of `make run`: self-check, one manual-gain flight with its figures,
    then the paper's table for the agent shipped for the scenario (manual vs static optimum vs RL)."""
    from quadgen.io.inputs import seed
    from quadgen.io.outputs import check_output_dir
    from quadgen.sim.scenarios import get_scenario, scenario_names

    parser = argparse.ArgumentParser(
        prog="quadgen run",
        description="The default end-to-end job (what `make run` does): quadgen selfcheck, quadgen simulate "
                    "(manual gains, figures in DIR/simulate) and quadgen evaluate (the paper's table and "
                    "figures 6-7 in DIR/evaluate) on one scenario.")
    parser.add_argument("--scenario", default="nominal",
                        help=f"disturbance scenario of both flights: {', '.join(scenario_names())} "
                             "or a scenario TOML file (default nominal)")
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
    "export": (_export, "bake a trained actor into generated/c as const arrays"),
    "sitl": (_sitl, "fly the compiled C autopilot (controller + actor) against the Python plant"),
    "optimize-gains": (_optimize_gains, "best static inner-loop gains in the agent's box (CMA-ES)"),
    "linearize": (_linearize, "closed-loop linearisation at a trim point (python-control)"),
    "certify": (_certify, "stability certificate over the whole action box"),
    "log": (_log, "the paper's metrics and figures on a PX4 flight log (ULog)"),
    "replay": (_replay, "fly a flight log's reference through the simulator: log vs simulation"),
    "identify": (_identify, "fit hover thrust, motor lag, inertias and drag of the plant to a flight log"),
    "robustness": (_robustness, "conditions x trajectories x vehicle mismatch: manual vs static vs an agent"),
    "run": (_run, "the default end-to-end job (what `make run` does)"),
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("quadgen")
    except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
        return "unknown (not installed)"


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch `quadgen COMMAND ...`; errors in user input exit with status 2 and one clear line,
    Ctrl-C with status 130 (after the command saved what it could)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-V", "--version"):
        print(f"quadgen {_version()}")
        return 0
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: quadgen [--version] COMMAND [options]\n\n"
              "`quadgen COMMAND --help` describes each command.\n\ncommands:")
        for name, (_, text) in COMMANDS.items():
            print(f"  {name:16s} {text}")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"quadgen: unknown command {name!r}; valid commands: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    try:
        return COMMANDS[name][0](rest)
    except _user_errors() as exc:
        print(f"quadgen {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"quadgen {name}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a file the command could not read or write: the system's reason, one line
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"quadgen {name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean bad user input (a file, a name, a value), reported in one line."""
    from quadgen.io.atomic import OutputError
    from quadgen.io.inputs import InputError
    from quadgen.logs.errors import LogError
    from quadgen.sim.backend import BackendError
    from quadgen.sim.scenarios import ScenarioError
    from quadgen.sim.trajectories import TrajectoryError

    errors: list[type[BaseException]] = [ParamsError, ScenarioError, TrajectoryError, BackendError, InputError,
                                         OutputError, LogError]
    try:
        from quadgen.rl.checkpoint import CheckpointError
        from quadgen.rl.config import ConfigError

        errors += [CheckpointError, ConfigError]
    except ImportError:  # pragma: no cover - the RL package is part of quadgen
        pass
    return tuple(errors)


if __name__ == "__main__":
    sys.exit(main())
