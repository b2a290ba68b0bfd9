"""`quadgen train`: DDPG (or TD3) on the batched gain-tuning environment, paper settings by default."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from quadgen.data.artefacts import DEFAULT_TRAIN, shown
from quadgen.io import jsonout
from quadgen.io.inputs import InputError, nonneg_float, positive_int, seed
from quadgen.io.outputs import check_output_dir
from quadgen.model.params import load_params
from quadgen.rl.checkpoint import LAST
from quadgen.rl.config import ConfigError, check_device, load_train_config, shipped_configs
from quadgen.rl.config import config_file as config_path
from quadgen.rl.run_folder import RunFolderError, latest_run_dir, next_run_dir, run_files
from quadgen.rl.train import load_resume_checkpoint, spent_budget, train
from quadgen.rl.training_task import (
    env_factory,
    greedy_evaluator,
    manual_baseline,
    plant_toml_body,
    selection_seeds,
    warm_start_action,
)
from quadgen.sim.conditions.cli_options import add_params_option, add_plant_params_option, add_scenario_option
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.input_envelope import add_force_option, check_flight_inputs
from quadgen.sim.conditions.params_record import params_dict, params_note, params_summary, params_toml
from quadgen.sim.conditions.plant_params import load_plant_params, plant_toml
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.learning.rewards import DEFAULT_REWARD, ERROR_UNITS, REWARD_HELP, REWARD_KINDS, check_reward

__all__ = ["train_main"]

RUN_JSON = "run.json"
PARAMS_TOML = "params.toml"
PLANT_TOML = "plant_params.toml"

_UNITS = {"episodes": "1", "env_steps": "1", "updates": "1", "wall_s": "s", "mean_reward": "reward units",
          "baseline_reward": "reward units", "manual_rmse": "rad", "best_rmse": "rad"}


def _parser():
    p = argparse.ArgumentParser(
        prog="quadgen train",
        description="Train the gain-tuning agent (DDPG by default, TD3 selectable) on the batched environment. "
                    "Each run writes episodes.csv, TensorBoard events, config.toml, params.toml, run.json and "
                    "the checkpoints ckpt_NNNNNN.pt, last.pt and best.pt into its own folder.",
        epilog="A fresh run never writes into a folder that holds another run: without --out it takes the next "
               "free runs/train-NNN; an --out that holds a run needs --resume (continue it) or --force (replace "
               "it). --resume-from OUT/ckpt_NNNNNN.pt continues it from that checkpoint (when last.pt is damaged). "
               "Ctrl-C saves a checkpoint and exits with status 130.")
    p.add_argument("--config", type=Path, metavar="FILE",
                   help=f"training TOML overriding {shown(DEFAULT_TRAIN)}, or the name of a shipped "
                        f"one: {', '.join(shipped_configs())} (with --resume: default OUT/config.toml)")
    add_scenario_option(p, default=None, note="with --resume: the run's")
    add_params_option(p, note=f"with --resume: default OUT/{PARAMS_TOML}")
    add_plant_params_option(p, note=f"with --resume: default OUT/{PLANT_TOML}")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run folder (default: a new runs/train-NNN; with --resume: the newest runs/train-NNN)")
    p.add_argument("--seed", type=seed, default=None, metavar="N",
                   help="random seed of the networks, noise and training flights (default: the config's, 0)")
    p.add_argument("--resume", action="store_true", help="continue the run in OUT exactly from OUT/last.pt")
    p.add_argument("--resume-from", type=Path, default=None, metavar="CKPT",
                   help="continue the run in CKPT's folder (OUT) from CKPT instead of last.pt, e.g. an intact "
                        "OUT/ckpt_NNNNNN.pt when last.pt is damaged; the episodes after it are dropped from the "
                        "log (implies --resume)")
    p.add_argument("--force", action="store_true",
                   help="start a fresh run in an --out that holds another run, deleting that run's files")
    add_force_option(p, "--force-envelope")
    p.add_argument("--episodes", type=positive_int, default=None, metavar="N",
                   help="stop after N episodes (max_episodes; episodes end num_envs at a time)")
    p.add_argument("--max-wall-s", type=nonneg_float, default=None, metavar="S",
                   help="stop after S seconds of training (max_wall_s, default 600; 0 = no time limit)")
    p.add_argument("--device", default=None, help="torch device: cpu or cuda (default: the config's, cpu)")
    p.add_argument("--reward", default=None, choices=list(REWARD_KINDS), help=REWARD_HELP)
    p.add_argument("--init-gains", type=Path, default=None, metavar="FILE",
                   help="warm start: a gains TOML (e.g. from quadgen optimize-gains) the actor starts from")
    p.add_argument("--eval-seeds", type=positive_int, default=None, metavar="K",
                   help="greedy evaluation flights per checkpoint that choose best.pt (default 1 on nominal, "
                        "3 otherwise; their seeds, 10000 to 9999+K, are used for nothing else)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--json", action="store_true", help="print a JSON summary at the end instead of a line of text")
    return p


def _recorded(out: Path) -> dict:
    """The CLI settings of the run in ``out`` (run.json), {} for a run of an older version."""
    path = out / RUN_JSON
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: unreadable ({exc}); the run's settings are needed to resume it") from None
    return data if isinstance(data, dict) else {}


def _setting(name: str, given, recorded: dict, default, out: Path):
    """A CLI setting of a resumed run: the recorded one; a different one given on the command line is refused."""
    if name not in recorded:
        return default if given is None else given
    if given is not None and given != recorded[name]:
        raise InputError(f"--{name.replace('_', '-')} {given} differs from the run's {recorded[name]!r} "
                         f"({out / RUN_JSON}); a resumed run goes on with the same task")
    return recorded[name]


def _available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the system has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _plant(given: Path | None, params, resumed: Path | None):
    """The run's simulated vehicle: ``--plant-params``, else (resuming) the run's OUT/plant_params.toml, else
    None (the controller's model); a resumed run refuses a different one."""
    recorded = resumed / PLANT_TOML if resumed is not None else None
    plant = load_plant_params(given, params) if given is not None else None
    if recorded is None:
        return plant
    before = load_plant_params(recorded, params) if recorded.is_file() else None
    if given is not None and (before is None or plant_toml_body(before) != plant_toml_body(plant)):
        raise InputError(f"--plant-params {given} differs from the simulated vehicle of the run "
                         f"({recorded if before is not None else 'the controller model'}); a resumed run goes on "
                         "with the same vehicle")
    return before if plant is None else plant


def _run_folder(args: argparse.Namespace) -> tuple[Path, Path | None]:
    """The run folder and, resuming, the checkpoint the run continues from (OUT/last.pt or --resume-from)."""
    resume = args.resume or args.resume_from is not None
    if resume and args.force:
        flag = "--resume-from" if args.resume_from is not None else "--resume"
        raise InputError(f"{flag} continues the run in OUT, --force replaces it: give one of them")
    if args.resume_from is not None:
        folder = args.resume_from.parent
        if args.out is not None and args.out.resolve() != folder.resolve():
            raise InputError(f"--resume-from {args.resume_from} is a checkpoint of the run in {folder}, not of "
                             f"--out {args.out}: a run continues in its own folder")
        return (args.out if args.out is not None else folder), args.resume_from
    if args.out is not None:
        out = args.out
    elif resume:
        out = latest_run_dir()
        if out is None:
            raise InputError("--resume without --out: no runs/train-NNN with a last.pt to continue; give --out DIR")
    else:
        out = next_run_dir()
    return out, (out / LAST if resume else None)


def _budget(cfg) -> str:
    """The run's budgets in words (the config's max_* after the command line's)."""
    parts = [f"{cfg.max_wall_s:g} s of wall time" if cfg.max_wall_s else "",
             f"{cfg.max_episodes} episode{'s' if cfg.max_episodes != 1 else ''}" if cfg.max_episodes else "",
             f"{cfg.max_env_steps} env steps" if cfg.max_env_steps else ""]
    return ", ".join(p for p in parts if p)


def _plan(cfg, params) -> str:
    """What the run does, said before it starts: vehicles, episode length, budget (a budget that ends
    before the first episodes do logs no episode, ``_summary_text``)."""
    return (f"{cfg.algorithm}, {cfg.num_envs} vehicles in parallel, episodes of {params.episode_steps} agent steps "
            f"({params.trajectory.duration_s:g} s flights) ending {cfg.num_envs} at a time; budget {_budget(cfg)}")


#: The stop rules of quadgen.rl.train in words.
_STOPPED = {"reward": "the reward rule (mean of the last {cfg.reward_window} episodes above the manual baseline + "
                      "{cfg.reward_margin:g})",
            "max_episodes": "the episode budget ({cfg.max_episodes})",
            "max_env_steps": "the env-step budget ({cfg.max_env_steps})",
            "max_wall_s": "the wall-clock budget ({cfg.max_wall_s:g} s)", "interrupted": "a signal"}


def _task_options(scenario: str, params_file: Path | None, plant) -> str:
    """The options that give `quadgen evaluate` the run's task (scenario, parameters, simulated vehicle)."""
    options = [("--scenario", scenario if scenario != "nominal" else None), ("--params", params_file),
               ("--plant-params", plant.source if plant is not None else None)]
    return "".join(f" {flag} {shlex.quote(str(value))}" for flag, value in options if value is not None)


def _summary_text(res, cfg, params, baseline: float, manual_rmse: float, task: str, out: Path,
                  fast_config: bool, unit: str = "rad") -> str:
    """The end of `quadgen train`: what was trained and where, how it compares with the manual gains, and
    what to run next (``task``: the options of the run's task, for `quadgen evaluate`); a run that finished no
    episode says why and what to change (``fast_config``: the run already uses the shipped fast config)."""
    head = (f"quadgen train: stopped by {_STOPPED.get(res.stop_reason, res.stop_reason).format(cfg=cfg)} after "
            f"{res.episodes} episodes ({res.env_steps} env steps, {res.updates} gradient steps) in {res.wall_s:.0f} s")
    lines = [head]
    if res.episodes:
        lines.append(f"  mean episode reward of the last {min(res.episodes, cfg.reward_window)}: "
                     f"{res.mean_reward:.0f} (manual gains: {baseline:.0f})")
    else:
        fast = "" if fast_config else ", or --config fast (the one-minute recipe, docs/training_speed.md)"
        step = res.env_steps // cfg.num_envs  # every vehicle flies its first episode until the first end
        where = (f"were at agent step {step} of {params.episode_steps}" if step < params.episode_steps
                 else f"had not finished their {params.episode_steps}-step episodes")
        lines.append(f"  no episode finished: the {cfg.num_envs} vehicles {where} when the budget ended; give a "
                     f"larger --max-wall-s{fast}")
    if res.best_checkpoint:
        lines.append(f"  best.pt: greedy RMSE {-res.best_score * 1e3:.3f} e-3 {unit} vs manual "
                     f"{manual_rmse * 1e3:.3f} e-3 {unit} (baseline flights): {res.best_checkpoint} (last.pt, "
                     "episodes.csv and TensorBoard events beside it)")
        lines.append(f"  next: quadgen evaluate {res.best_checkpoint}{task} --seeds 4 (manual vs static optimum "
                     f"vs this agent); tensorboard --logdir {out}")
    else:
        lines.append(f"  no best.pt (no evaluation flight ran); last checkpoint: {res.checkpoint}")
    return "\n".join(lines)


def train_main(argv: Sequence[str]) -> int:
    """Entry of `quadgen train`."""
    args = _parser().parse_args(argv)
    # 1. The run folder.
    out, source = _run_folder(args)
    args.resume = source is not None
    recorded = _recorded(out) if args.resume else {}
    if source is not None and not source.is_file():
        load_resume_checkpoint(source)  # the reason, in one line
    if not args.resume and not args.force and run_files(out):
        raise RunFolderError(f"{out} already holds a training run: continue it with --resume, replace it with "
                             "--force, or choose another --out")

    # 2. Every input, before any flight or file.
    params_file = args.params
    if params_file is None and args.resume and (out / PARAMS_TOML).is_file():
        params_file = out / PARAMS_TOML
    params = load_params(params_file)
    if args.resume and args.params is not None and (out / PARAMS_TOML).is_file() \
            and params_dict(load_params(out / PARAMS_TOML)) != params_dict(params):
        raise InputError(f"--params {args.params} differs from the parameters of the run ({out / PARAMS_TOML}); "
                         "a resumed run goes on with the same vehicle")
    plant = _plant(args.plant_params, params, out if args.resume else None)
    scenario = _setting("scenario", args.scenario, recorded, "nominal", out)
    reward = _setting("reward", args.reward, recorded, DEFAULT_REWARD, out)
    init_gains = load_gains(args.init_gains, params) if args.init_gains is not None else None
    check_flight_inputs(params, get_scenario(scenario), scenario, plant, init_gains, str(args.init_gains),
                        force=args.force_envelope)
    overrides: dict = {k: v for k, v in (("seed", args.seed), ("device", args.device),
                                         ("max_episodes", args.episodes), ("max_wall_s", args.max_wall_s))
                       if v is not None}
    if args.init_gains is not None:
        overrides["initial_action"] = warm_start_action(args.init_gains, params)
    config_file = args.config
    if config_file is None and args.resume and (out / "config.toml").is_file():
        config_file = out / "config.toml"
    cfg = load_train_config(config_file, overrides)
    check_device(cfg)
    if source is not None:  # a spent budget is refused now, before the baseline flights
        spent_budget(cfg, load_resume_checkpoint(source), out)
    if abs(cfg.Ts - params.agent.period_s) > 1e-12:
        raise ConfigError(f"'Ts' = {cfg.Ts:g} s in the training config, but the environment's agent period is "
                          f"{params.agent.period_s:g} s (parameter agent.period_s): the OU noise would be scaled "
                          "for another step; set Ts to the agent period")
    n_eval = args.eval_seeds if args.eval_seeds is not None else (
        len(recorded["eval_seeds"]) if "eval_seeds" in recorded else None)
    eval_seeds = selection_seeds(get_scenario(scenario), n_eval)
    if "eval_seeds" in recorded and recorded["eval_seeds"] != eval_seeds:
        raise InputError(f"--eval-seeds {len(eval_seeds)} differs from the run's {len(recorded['eval_seeds'])} "
                         f"({out / RUN_JSON}); best.pt must be chosen on the same flights")
    note = params_note(params)
    if note:
        print(note, file=sys.stderr)
    cpus = _available_cpus()
    if cfg.device == "cpu" and cfg.torch_threads > cpus:
        print(f"quadgen train: note: torch_threads = {cfg.torch_threads} but this process may use {cpus} CPU"
              f"{'s' if cpus > 1 else ''}; the threads will wait for each other (set torch_threads = {cpus} in "
              "the config, which changes the float rounding of the run)", file=sys.stderr)

    # 3. The outputs, before the long work.
    check_output_dir(out)
    start = f"resuming {out} from {source.name}" if source is not None and source.name != LAST else (
        f"resuming {out}" if source is not None else f"training into {out}")
    print(f"quadgen train: {start}: {_plan(cfg, params)}", file=sys.stderr)
    run = {"format": "quadgen.train.run", "scenario": scenario, "reward": reward, "eval_seeds": eval_seeds,
           "init_gains": str(args.init_gains) if args.init_gains else recorded.get("init_gains"),
           "params": params_summary(params)}

    if plant is not None:
        run["plant_params"] = plant.source
    baseline, manual_rmse = manual_baseline(params, scenario, min(cfg.num_envs, 4), cfg.seed, reward,
                                            cfg.initial_action, plant)
    unit = ERROR_UNITS[check_reward(reward).error]
    if not args.json:
        print(f"manual-gain baseline on '{scenario}': episode reward {baseline:.0f}, "
              f"RMSE {manual_rmse * 1e3:.3f} e-3 {unit}", file=sys.stderr)

    extra = {RUN_JSON: jsonout.dumps(run, indent=2) + "\n", PARAMS_TOML: params_toml(params)}
    if plant is not None:
        extra[PLANT_TOML] = plant_toml(plant)
    res = train(env_factory(params, scenario, reward, cfg, plant), cfg, out, baseline_reward=baseline,
                resume=args.resume, progress=not args.no_progress,
                evaluator=greedy_evaluator(params, scenario, eval_seeds, plant, reward), overwrite=args.force,
                extra_files=extra, resume_from=source)
    summary = {"stop_reason": res.stop_reason, "episodes": res.episodes, "env_steps": res.env_steps,
               "updates": res.updates, "wall_s": res.wall_s, "mean_reward": res.mean_reward,
               "baseline_reward": baseline, "manual_rmse": manual_rmse, "out": str(out),
               "checkpoint": str(res.checkpoint) if res.checkpoint else None, "scenario": scenario,
               "best_checkpoint": str(res.best_checkpoint) if res.best_checkpoint else None,
               "best_rmse": -res.best_score if res.best_checkpoint else None,
               "units": _UNITS | {"manual_rmse": unit, "best_rmse": unit}}
    print(jsonout.dumps(summary) if args.json else
          _summary_text(res, cfg, params, baseline, manual_rmse, _task_options(scenario, params_file, plant), out,
                        config_file is not None and Path(config_path(config_file)).resolve()
                        == Path(shipped_configs().get("fast", "")).resolve(), unit))
    if res.stop_reason == "interrupted":
        sig = res.interrupt_signal or signal.SIGINT
        print(f"quadgen train: interrupted by {signal.Signals(sig).name}; checkpoint saved, continue with: "
              f"quadgen train --resume --out {out}", file=sys.stderr)
        return 128 + int(sig)
    return 0


if __name__ == "__main__":
    sys.exit(train_main(sys.argv[1:]))
