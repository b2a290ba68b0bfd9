"""The sweep file (TOML): schema, types and the checks that name the table, the key and the value.

A sweep names a grid (training seeds x scenarios x training configs x any config key as an axis),
optionally a search over config keys, the settings every training shares, the evaluation (the paper's
table: manual vs static optimum vs RL, paired per seed) and the resources of each trial.  Paths in the
file are relative to the file's own folder.  See docs/sweeps.md for the whole schema and examples.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadgen.sim.learning.rewards import DEFAULT_REWARD

EVALUATION_KINDS = ("table",)
CHECKPOINTS = ("best", "last")
#: Trial figures a search may optimise (see quadgen.sweep.trial.FIGURES).
SEARCH_METRICS = ("tuned_rmse", "change_pct", "tuned_vs_static_pct", "tuned_vs_static_mean_pct",
                  "holdout_tuned_rmse", "holdout_change_pct", "holdout_tuned_vs_static_pct",
                  "holdout_tuned_vs_static_mean_pct")


class SweepError(ValueError):
    """A sweep file, or a sweep folder, that cannot be run as asked."""


@dataclass(frozen=True)
class EvalSet:
    """Seeded evaluation flights: seeds first_seed, ..., first_seed + seeds - 1."""

    first_seed: int = 0
    seeds: int = 1

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.seeds))


@dataclass(frozen=True)
class Evaluation:
    """What each trial flies after training: the paper's table on ``main`` (and ``holdout``) seeds."""

    kind: str = "table"
    main: EvalSet = EvalSet()
    holdout: EvalSet | None = None
    static: str | dict[str, str] = "auto"   # "auto", "none", a gains file, or {scenario label: those}
    checkpoint: str = "best"


@dataclass(frozen=True)
class Resources:
    """Per trial: CPUs and GPUs Ray reserves; how many trials run at once (0: as many as fit)."""

    cpus: float = 1.0
    gpus: float = 0.0
    max_concurrent: int = 0


@dataclass(frozen=True)
class SearchDim:
    """One searched config key: a float/int range (``log`` for a log-uniform draw) or a list of values."""

    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    values: tuple[Any, ...] = ()


@dataclass(frozen=True)
class Search:
    """Optuna (through Ray Tune) over config keys: ``samples`` trainings, ``metric`` minimised or maximised."""

    metric: str
    mode: str
    samples: int
    seed: int
    space: dict[str, SearchDim]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, type-checked sweep file (config values are checked when the grid is expanded)."""

    path: Path
    name: str
    description: str
    seeds: tuple[int, ...]
    scenarios: tuple[str, ...]
    configs: tuple[str, ...]
    keys: dict[str, tuple[Any, ...]]
    reward: str
    init_gains: str | None
    select_seeds: int | None
    params: str | None
    set: dict[str, Any]
    evaluation: Evaluation
    resources: Resources
    search: Search | None = None
    text: str = field(default="", repr=False, compare=False)

    @property
    def folder(self) -> Path:
        return self.path.parent

    def resolve(self, relative: str) -> Path:
        """A path of the file, relative to the file's folder (absolute paths stay)."""
        return (self.folder / Path(relative).expanduser()).resolve()


_TOP = {"name", "description", "grid", "train", "evaluation", "resources", "search"}
_GRID = {"seeds", "scenarios", "configs", "keys"}
_TRAIN = {"reward", "init_gains", "select_seeds", "params", "set"}
_EVAL = {"kind", "first_seed", "seeds", "static", "checkpoint", "holdout"}
_EVALSET = {"first_seed", "seeds"}
_RES = {"cpus", "gpus", "max_concurrent"}
_SEARCH = {"metric", "mode", "samples", "seed", "space"}
_DIM = {"low", "high", "log", "int", "values"}


def _table(data: Any, where: str, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise SweepError(f"{where} must be a table, got {data!r}")
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise SweepError(f"{where}: unknown key {unknown[0]!r} (valid keys: {', '.join(sorted(allowed))})")
    return data


def _free_table(data: Any, where: str) -> dict[str, Any]:
    """A table whose keys are the user's (config keys), checked later."""
    if not isinstance(data, dict):
        raise SweepError(f"{where} must be a table, got {data!r}")
    return data


def _int(value: Any, where: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SweepError(f"{where} must be an integer >= {minimum}, got {value!r}")
    return value


def _number(value: Any, where: str, minimum: float = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < minimum:
        raise SweepError(f"{where} must be a finite number >= {minimum:g}, got {value!r}")
    return float(value)


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise SweepError(f"{where} must be a non-empty string, got {value!r}")
    return value.strip()


def _list(value: Any, where: str, item, unique: bool = True) -> tuple[Any, ...]:
    if not isinstance(value, list) or not value:
        raise SweepError(f"{where} must be a non-empty list, got {value!r}")
    items = tuple(item(v, f"{where}[{i}]") for i, v in enumerate(value))
    if unique:
        seen: list[Any] = []
        for v in items:
            if v in seen:
                raise SweepError(f"{where}: {v!r} appears twice")
            seen.append(v)
    return items


def _any(value: Any, where: str) -> Any:
    return value


def _eval_set(data: Any, where: str) -> EvalSet:
    data = _table(data, where, _EVALSET)
    return EvalSet(first_seed=_int(data.get("first_seed", 0), f"{where}.first_seed"),
                   seeds=_int(data.get("seeds", 1), f"{where}.seeds", 1))


def _static(value: Any, where: str) -> str | dict[str, str]:
    if isinstance(value, dict):
        if not value:
            raise SweepError(f"{where} must not be an empty table")
        return {str(k): _string(v, f"{where}.{k}") for k, v in value.items()}
    return _string(value, where)


def _evaluation(data: Any) -> Evaluation:
    data = _table(data, "[evaluation]", _EVAL)
    kind = data.get("kind", "table")
    if kind not in EVALUATION_KINDS:
        raise SweepError(f"[evaluation].kind: unknown kind {kind!r} (valid: {', '.join(EVALUATION_KINDS)})")
    checkpoint = data.get("checkpoint", "best")
    if checkpoint not in CHECKPOINTS:
        raise SweepError(f"[evaluation].checkpoint must be one of {', '.join(CHECKPOINTS)}, got {checkpoint!r}")
    main = _eval_set({k: data[k] for k in _EVALSET if k in data}, "[evaluation]")
    holdout = _eval_set(data["holdout"], "[evaluation.holdout]") if "holdout" in data else None
    return Evaluation(kind=kind, main=main, holdout=holdout, static=_static(data.get("static", "auto"),
                      "[evaluation].static"), checkpoint=checkpoint)


def _resources(data: Any) -> Resources:
    data = _table(data, "[resources]", _RES)
    cpus = _number(data.get("cpus", 1), "[resources].cpus")
    gpus = _number(data.get("gpus", 0), "[resources].gpus")
    if cpus == 0 and gpus == 0:
        raise SweepError("[resources]: a trial needs cpus > 0 or gpus > 0")
    return Resources(cpus=cpus, gpus=gpus, max_concurrent=_int(data.get("max_concurrent", 0),
                                                                   "[resources].max_concurrent"))


def _dim(name: str, data: Any) -> SearchDim:
    where = f"[search.space].{name}"
    data = _table(data, where, _DIM)
    if "values" in data:
        if set(data) - {"values"}:
            raise SweepError(f"{where}: give either 'values' or 'low'/'high', not both")
        return SearchDim(values=_list(data["values"], f"{where}.values", _any))
    if "low" not in data or "high" not in data:
        raise SweepError(f"{where}: give 'low' and 'high' (a range) or 'values' (a list)")
    integer = data.get("int", False)
    log = data.get("log", False)
    if not isinstance(integer, bool) or not isinstance(log, bool):
        raise SweepError(f"{where}: 'int' and 'log' must be true or false")
    low = _number(data["low"], f"{where}.low", -math.inf)
    high = _number(data["high"], f"{where}.high", -math.inf)
    if not low < high:
        raise SweepError(f"{where}: 'low' ({low:g}) must be below 'high' ({high:g})")
    if log and low <= 0:
        raise SweepError(f"{where}: a log range needs 'low' > 0, got {low:g}")
    if integer and (low != int(low) or high != int(high)):
        raise SweepError(f"{where}: an integer range needs integer bounds, got {low:g}, {high:g}")
    return SearchDim(low=low, high=high, log=log, integer=integer)


def _search(data: Any) -> Search:
    data = _table(data, "[search]", _SEARCH)
    metric = data.get("metric", "tuned_vs_static_pct")
    if metric not in SEARCH_METRICS:
        raise SweepError(f"[search].metric: unknown figure {metric!r} (valid: {', '.join(SEARCH_METRICS)})")
    mode = data.get("mode", "min")
    if mode not in ("min", "max"):
        raise SweepError(f"[search].mode must be \"min\" or \"max\", got {mode!r}")
    space = _free_table(data.get("space", {}), "[search.space]")
    if not space:
        raise SweepError("[search.space] must name at least one config key to search")
    return Search(metric=metric, mode=mode, samples=_int(data.get("samples", 8), "[search].samples", 1),
                  seed=_int(data.get("seed", 0), "[search].seed"),
                  space={name: _dim(name, dim) for name, dim in space.items()})


def parse_sweep(data: dict[str, Any], path: Path, text: str = "") -> SweepSpec:
    """A :class:`SweepSpec` from the TOML's dict; SweepError naming the first problem."""
    data = _table(data, "the top level", _TOP)  # load_sweep puts the path in front
    grid = _table(data.get("grid", {}), "[grid]", _GRID)
    train = _table(data.get("train", {}), "[train]", _TRAIN)
    keys = _free_table(grid.get("keys", {}), "[grid.keys]")
    select = train.get("select_seeds")
    return SweepSpec(
        path=path,
        name=_string(data.get("name", path.stem), "name"),
        description=str(data.get("description", "")),
        seeds=_list(grid.get("seeds", [0]), "[grid].seeds", _int),
        scenarios=_list(grid.get("scenarios", ["nominal"]), "[grid].scenarios", _string),
        configs=_list(grid.get("configs", ["default"]), "[grid].configs", _string),
        keys={k: _list(v, f"[grid.keys].{k}", _any) for k, v in keys.items()},
        reward=_string(train.get("reward", DEFAULT_REWARD), "[train].reward"),
        init_gains=_string(train["init_gains"], "[train].init_gains") if "init_gains" in train else None,
        select_seeds=None if select is None else _int(select, "[train].select_seeds", 1),
        params=_string(train["params"], "[train].params") if "params" in train else None,
        set=dict(_free_table(train.get("set", {}), "[train.set]")),
        evaluation=_evaluation(data.get("evaluation", {})),
        resources=_resources(data.get("resources", {})),
        search=_search(data["search"]) if "search" in data else None,
        text=text,
    )


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and type-check a sweep file (SweepError if missing, not TOML, or malformed)."""
    path = Path(path).expanduser().resolve()
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise SweepError(f"sweep file not found: {path}") from None
    except IsADirectoryError:
        raise SweepError(f"sweep file is a folder: {path}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None
    try:
        return parse_sweep(data, path, text)
    except SweepError as exc:
        raise SweepError(f"{path}: {exc}") from None
