"""Grid expansion: a sweep file -> one self-contained, JSON-able spec per trial (or a search's base spec).

Every input a trial needs travels inside its spec (the full training config, the scenario's fields,
the text of the parameter and static-gains files), so a worker on another machine needs quadgen
installed but none of the sweep's files.  Everything is validated here, before the first training:
each trial's config is built with :func:`quadgen.rl.config.load_train_config`, scenarios, gains and
parameter files are read.  Trial ids are readable and stable: ``<scenario>-<config>[-key=value...]-seed<N>``;
a group is a trial id without its seed (the trials whose mean and standard error the summary gives).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadgen.data.artefacts import static_set
from quadgen.model.params import load_params, read_toml
from quadgen.rl.config import ConfigError, TrainConfig, config_from_dict, load_train_config
from quadgen.rl.shipped import shipped
from quadgen.rl.training_task import warm_start_action
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.conditions.scenario_config import ScenarioError
from quadgen.sim.conditions.scenario_files import scenario_from_table
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.learning.env import REWARDS
from quadgen.sweep.spec import SearchDim, SweepError, SweepSpec

_SAFE = re.compile(r"[^A-Za-z0-9._=+-]")


@dataclass(frozen=True)
class Plan:
    """The expanded sweep: ``trials`` (grid) or ``base`` (the search's fixed part), both JSON-able."""

    spec: SweepSpec
    trials: list[dict[str, Any]]
    base: dict[str, Any] | None = None

    @property
    def is_search(self) -> bool:
        return self.base is not None

    def record(self) -> dict[str, Any]:
        """What DIR/sweep.json keeps to check a resumed sweep against (see quadgen.sweep.records)."""
        out: dict[str, Any] = {"name": self.spec.name, "file": str(self.spec.path)}
        if self.is_search:
            s = self.spec.search
            out["search"] = {"metric": s.metric, "mode": s.mode, "samples": s.samples, "seed": s.seed,
                             "space": {k: _dim_dict(d) for k, d in s.space.items()}, "base": self.base}
        else:
            out["trials"] = {t["id"]: t for t in self.trials}
        return out


def _dim_dict(d: SearchDim) -> dict[str, Any]:
    if d.values:
        return {"values": list(d.values)}
    return {"low": d.low, "high": d.high, "log": d.log, "int": d.integer}


def fmt_value(value: Any, digits: int = 6) -> str:
    """An axis value as it appears in a trial id (floats to ``digits`` significant digits)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple)):
        return "_".join(fmt_value(v, digits) for v in value) or "none"
    return str(value)


def safe_name(text: str) -> str:
    """``text`` with every character outside [A-Za-z0-9._=+-] replaced by '_' (a folder name)."""
    return _SAFE.sub("_", text)


def search_trial_id(base: dict[str, Any], values: dict[str, Any]) -> str:
    """The id of a search trial: its group, the sampled values (4 digits) and a hash of the exact ones."""
    exact = json.dumps({k: values[k] for k in sorted(values)}, sort_keys=True)
    digest = hashlib.sha1(exact.encode()).hexdigest()[:6]
    shown = "-".join(f"{k}={fmt_value(values[k], 4)}" for k in sorted(values))
    return safe_name(f"{base['group']}-{shown}-seed{base['seed']}-{digest}")


def _is_file(text: str) -> bool:
    return text.endswith(".toml") or "/" in text or "\\" in text


def _scenario(spec: SweepSpec, entry: str) -> dict[str, Any]:
    """``{"label", "name"}`` for a named scenario, ``{"label", "base", "table", "file"}`` for a scenario file
    (the file's keys, read again on the worker by :func:`quadgen.sim.conditions.scenario_files.scenario_from_table`)."""
    if not _is_file(entry):
        try:
            scen = get_scenario(entry)
        except ScenarioError as exc:
            raise SweepError(f"[grid].scenarios: {exc}") from None
        return {"label": scen.name, "name": scen.name}
    path = spec.resolve(entry)
    table = read_toml(path, "scenario file", SweepError)
    try:
        scenario_from_table(table, default_name=path.stem, source=str(path))
    except ScenarioError as exc:
        raise SweepError(str(exc)) from None
    return {"label": safe_name(path.stem), "base": table.get("base"), "table": table, "file": str(path)}


def scenario_config(entry: dict[str, Any]):
    """The :class:`ScenarioConfig` of a trial spec's scenario entry."""
    if "name" in entry:
        return get_scenario(entry["name"])
    return scenario_from_table(entry["table"], default_name=entry["label"], source=entry.get("file"))


def _named_base(scen: dict[str, Any]) -> str | None:
    return scen.get("name") or scen.get("base")


def _static_file(spec: SweepSpec, scen: dict[str, Any], choice: str) -> Path | None:
    """The static gains file of ``choice`` ("auto": the one shipped for the scenario or its base)."""
    if choice == "none":
        return None
    if choice == "auto":
        base = _named_base(scen)
        return shipped(static_set(base)) if base else None
    return spec.resolve(choice)


def _static_choice(spec: SweepSpec, scen: dict[str, Any]) -> str:
    static = spec.evaluation.static
    if isinstance(static, str):
        return static
    if scen["label"] not in static:
        raise SweepError(f"[evaluation].static names no gains for scenario {scen['label']!r} "
                         f"(it names {', '.join(static)})")
    return static[scen["label"]]


def _config_entry(spec: SweepSpec, entry: str) -> tuple[str, Path | None]:
    if entry == "default":
        return "default", None
    path = spec.resolve(entry)
    if not path.is_file():
        raise SweepError(f"[grid].configs: training config not found: {path}")
    return safe_name(path.stem), path


def _unique(labels: list[str], where: str) -> None:
    for label in labels:
        if labels.count(label) > 1:
            raise SweepError(f"{where}: two entries share the label {label!r} (file names must differ)")


def _check_keys(spec: SweepSpec) -> None:
    valid = set(TrainConfig.__dataclass_fields__)
    searched = set(spec.search.space) if spec.search else set()
    for where, names in (("[grid.keys]", spec.keys), ("[train.set]", spec.set), ("[search.space]", searched)):
        for name in names:
            if name not in valid:
                raise SweepError(f"{where}: {name!r} is not a training config key "
                                 f"(valid keys: {', '.join(sorted(valid))})")
            if name == "seed":
                raise SweepError(f"{where}: the training seed is the axis [grid].seeds, not a config key here")
    for a, b, names in (("[grid.keys]", "[train.set]", set(spec.keys) & set(spec.set)),
                        ("[search.space]", "[train.set]", searched & set(spec.set)),
                        ("[search.space]", "[grid.keys]", searched & set(spec.keys))):
        if names:
            raise SweepError(f"{a} and {b} both set {sorted(names)[0]!r}")
    if spec.init_gains and "initial_action" in set(spec.set) | set(spec.keys) | searched:
        raise SweepError("[train].init_gains and the config key 'initial_action' both set the warm start")


def expand(spec: SweepSpec) -> Plan:
    """Validate everything and expand the grid (SweepError, ConfigError, ParamsError on bad input)."""
    if spec.reward not in REWARDS:
        raise SweepError(f"[train].reward: unknown reward {spec.reward!r} (valid: {', '.join(REWARDS)})")
    _check_keys(spec)
    params_path = spec.resolve(spec.params) if spec.params else None
    params = load_params(params_path)
    params_text = params_path.read_text() if params_path else None
    scenarios = [_scenario(spec, s) for s in spec.scenarios]
    _unique([s["label"] for s in scenarios], "[grid].scenarios")
    configs = [_config_entry(spec, c) for c in spec.configs]
    _unique([c[0] for c in configs], "[grid].configs")

    statics: dict[str, tuple[str | None, str | None]] = {}
    warm: dict[str, list[float]] = {}
    for scen in scenarios:
        static = _static_file(spec, scen, _static_choice(spec, scen))
        if static is not None:
            load_gains(static, params)  # checked now, not after the training
            statics[scen["label"]] = (str(static), static.read_text())
        else:
            statics[scen["label"]] = (None, None)
        if spec.init_gains:
            gains = (_static_file(spec, scen, "auto") if spec.init_gains == "static"
                     else spec.resolve(spec.init_gains))
            if gains is None:
                raise SweepError(f"[train].init_gains = \"static\": no static optimum is shipped for scenario "
                                 f"{scen['label']!r}; give a gains file")
            warm[scen["label"]] = warm_start_action(gains, params)
    metric = spec.search.metric if spec.search else ""
    if "vs_static" in metric and any(v[0] is None for v in statics.values()):
        raise SweepError(f"[search].metric {metric!r} needs a static optimum ([evaluation].static)")
    if metric.startswith("holdout") and spec.evaluation.holdout is None:
        raise SweepError(f"[search].metric {metric!r} needs [evaluation.holdout]")

    axes = list(spec.keys)
    trials: list[dict[str, Any]] = []
    for scen, (label, path), values, seed in itertools.product(
            scenarios, configs, itertools.product(*spec.keys.values()), spec.seeds):
        axis = dict(zip(axes, values, strict=True))
        overrides = {**spec.set, **axis, "seed": seed}
        if scen["label"] in warm:
            overrides["initial_action"] = warm[scen["label"]]
        where = f"trial {scen['label']} / {label}" + "".join(f" / {k} = {v!r}" for k, v in axis.items())
        try:
            cfg = load_train_config(path, overrides)
            # a trial never runs more torch threads than the CPUs reserved for it: trials that run
            # side by side would otherwise make each other's threads wait
            threads = max(1, int(spec.resources.cpus))
            if cfg.torch_threads > threads:
                cfg = cfg.replace(torch_threads=threads)
        except ConfigError as exc:
            raise SweepError(f"{where}: {exc}") from None
        group = safe_name("-".join([scen["label"], label, *(f"{k}={fmt_value(v)}" for k, v in axis.items())]))
        static_source, static_text = statics[scen["label"]]
        trials.append({
            "id": f"{group}-seed{seed}", "group": group, "seed": seed, "scenario": scen, "config_label": label,
            "config_file": str(path) if path else None, "axes": axis, "config": cfg.to_dict(),
            "reward": spec.reward, "select_seeds": spec.select_seeds, "params_text": params_text,
            "evaluation": {"kind": spec.evaluation.kind, "checkpoint": spec.evaluation.checkpoint,
                           "seeds": spec.evaluation.main.seed_list,
                           "holdout": spec.evaluation.holdout.seed_list if spec.evaluation.holdout else None,
                           "static_source": static_source, "static_text": static_text},
        })
    ids = [t["id"] for t in trials]
    _unique(ids, "[grid] (trial ids: axis values that differ only beyond 6 digits)")
    if spec.search is None:
        return Plan(spec=spec, trials=trials)
    if len(trials) != 1:
        raise SweepError(f"a [search] runs on one grid cell (one seed, scenario and config, no [grid.keys]); "
                         f"this grid has {len(trials)}")
    base = trials[0]
    _check_space(spec, base)
    return Plan(spec=spec, trials=[], base=base)


def _check_space(spec: SweepSpec, base: dict[str, Any]) -> None:
    """Every end of every searched range (every listed value) must give a valid config."""
    for name, dim in spec.search.space.items():
        probes = list(dim.values) if dim.values else [dim.low, dim.high]
        if dim.integer:
            probes = [int(v) for v in probes]
        for value in probes:
            try:
                config_from_dict({name: value}, source="<search>", base=base["config"])
            except ConfigError as exc:
                raise SweepError(f"[search.space].{name} = {value!r}: {exc}") from None


def search_space(spec: SweepSpec) -> dict[str, Any]:
    """The search space as Optuna distributions (what Ray Tune's OptunaSearch takes)."""
    from optuna import distributions as od

    space: dict[str, Any] = {}
    for name, dim in spec.search.space.items():
        if dim.values:
            space[name] = od.CategoricalDistribution(list(dim.values))
        elif dim.integer:
            space[name] = od.IntDistribution(int(dim.low), int(dim.high), log=dim.log)
        else:
            space[name] = od.FloatDistribution(dim.low, dim.high, log=dim.log)
    return space
