"""Training configuration: every hyperparameter of docs/spec.md section 5 (table 5) as a named, validated field.

``load_train_config(path)`` reads the shipped ``quadgen/data/default_train.toml`` and lets a user TOML
file override any subset of it.  Unknown keys are refused and every check names the field and the value.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from quadgen.codegen.paths import configs_dir
from quadgen.data import artefacts
from quadgen.io.atomic import write_text
from quadgen.model import layout
from quadgen.model.params import read_toml
from quadgen.sim.conditions.scenario_config import ScenarioError
from quadgen.sim.learning.randomize import randomize_from_dict

#: The torch devices a config may name (checked without torch; :func:`check_device` asks torch whether
#: this machine has it).
_DEVICE = re.compile(r"(cpu|cuda|mps)(:\d+)?")


class ConfigError(ValueError):
    """A training configuration is malformed or out of range."""


@dataclass(frozen=True)
class TrainConfig:
    """DDPG / TD3 hyperparameters, budgets and bookkeeping (defaults: ``default_train.toml``)."""

    algorithm: str = "ddpg"
    seed: int = 0
    device: str = "cpu"
    torch_threads: int = 2
    num_envs: int = 16
    Ts: float = 0.05
    gamma: float = 0.99
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    l2: float = 1e-5
    adam_eps: float = 1e-8
    batch_size: int = 1024
    buffer_size: int = 1_000_000
    tau: float = 1e-3
    ou_mu: float = 0.0
    ou_theta: float = 0.15
    ou_sigma: float = 0.3
    ou_sigma_decay: float = 0.0
    ou_sigma_min: float = 0.0
    learning_starts: int = 1024
    updates_per_step: float = 1.0
    actor_final_init: float = 3e-3
    initial_action: tuple[float, ...] = ()
    actor_warmup: int = 0
    actor_anchor: float = 0.0
    actor_smoothness: float = 0.0
    policy_delay: int = 2
    target_noise: float = 0.2
    target_noise_clip: float = 0.5
    max_episodes: int = 0
    max_env_steps: int = 0
    max_wall_s: float = 600.0
    reward_window: int = 32
    reward_margin: float = 400.0
    checkpoint_every: int = 32
    keep_checkpoints: int = 3
    select_confidence: float = 0.0
    obs_mean: tuple[float, ...] = ()
    obs_scale: tuple[float, ...] = ()
    # The agent's observation kind (quadgen/model/observation.py): "paper" or "tracking".
    observation: str = "paper"
    # Learner implementation and critic width (docs/training_speed.md); none of them changes table 5.
    learner: str = "fused"
    overlap_env: bool = False
    critic_hidden: int = 128
    lr_decay_updates: int = 0
    lr_decay_final: float = 0.1
    # Domain randomisation: the [randomize] table (quadgen.sim.learning.randomize), normalised; {} = none.
    randomize: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _coerce(f.name, getattr(self, f.name)))
        _validate(self)

    def to_dict(self) -> dict[str, Any]:
        """Plain TOML-able dict (tuples as lists)."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in fields(self)}

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with some fields changed (validated; values coerced as from TOML)."""
        return config_from_dict({**self.to_dict(), **changes}, source="<replace>", base={})

    @property
    def effective_learning_starts(self) -> int:
        """Transitions needed before the first gradient step: at least one minibatch."""
        return max(self.learning_starts, self.batch_size)


#: Fields a resumed run may change (budgets, stopping, checkpointing, placement); every other field must
#: equal the checkpoint's so that the continuation is the same computation.
RESUMABLE_FIELDS: frozenset[str] = frozenset({
    "max_episodes", "max_env_steps", "max_wall_s", "reward_window", "reward_margin",
    "checkpoint_every", "keep_checkpoints", "device", "select_confidence", "learner",
})

_TYPES: dict[str, str] = {f.name: str(f.type) for f in fields(TrainConfig)}


def _coerce(name: str, value: Any) -> Any:
    kind = _TYPES[name]
    if kind == "dict":  # the [randomize] table: validated and normalised (ranges as lists, scenario as a table)

        try:
            return randomize_from_dict(value).to_dict()
        except ScenarioError as exc:
            raise ConfigError(str(exc)) from None
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"'{name}' must be true or false, got {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"'{name}' must be a string, got {value!r}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"'{name}' must be an integer, got {value!r}")
        return value
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"'{name}' must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"'{name}' must be finite, got {value!r}")
        return float(value)
    # tuple[float, ...]
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"'{name}' must be a list of numbers, got {value!r}")
    return tuple(_coerce_item(name, i, v) for i, v in enumerate(value))


def _coerce_item(name: str, i: int, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"'{name}[{i}]' must be a finite number, got {v!r}")
    return float(v)


def _check(ok: bool, name: str, value: Any, rule: str) -> None:
    if not ok:
        raise ConfigError(f"'{name}' = {value!r}: {rule}")


def _validate(c: TrainConfig) -> None:
    _check(c.algorithm in ("ddpg", "td3"), "algorithm", c.algorithm, 'must be "ddpg" or "td3"')
    _check(c.learner in ("fused", "autograd"), "learner", c.learner, 'must be "fused" or "autograd"')
    _check(c.critic_hidden >= 1, "critic_hidden", c.critic_hidden, "must be >= 1")
    _check(c.lr_decay_updates >= 0, "lr_decay_updates", c.lr_decay_updates, "must be >= 0 (0 = constant rates)")
    _check(0.0 <= c.lr_decay_final <= 1.0, "lr_decay_final", c.lr_decay_final, "must be in [0, 1]")
    _check(c.observation in layout.OBSERVATIONS, "observation", c.observation,
           f"must be one of {', '.join(repr(k) for k in layout.OBSERVATIONS)}")
    if not (isinstance(c.device, str) and _DEVICE.fullmatch(c.device)):
        raise ConfigError(f"'device' = {c.device!r}: not a device quadgen trains on (cpu, cuda, cuda:N or mps)")
    _check(c.seed >= 0, "seed", c.seed, "must be >= 0")
    _check(c.torch_threads >= 1, "torch_threads", c.torch_threads, "must be >= 1")
    _check(c.num_envs >= 1, "num_envs", c.num_envs, "must be >= 1")
    _check(c.Ts > 0, "Ts", c.Ts, "must be > 0")
    _check(0.0 <= c.gamma <= 1.0, "gamma", c.gamma, "must be in [0, 1]")
    for name in ("actor_lr", "critic_lr", "adam_eps"):
        _check(getattr(c, name) > 0, name, getattr(c, name), "must be > 0")
    _check(c.l2 >= 0, "l2", c.l2, "must be >= 0")
    _check(c.batch_size >= 1, "batch_size", c.batch_size, "must be >= 1")
    _check(c.buffer_size >= c.batch_size, "buffer_size", c.buffer_size,
           f"must be >= batch_size ({c.batch_size})")
    _check(0.0 < c.tau <= 1.0, "tau", c.tau, "must be in (0, 1]")
    _check(c.ou_theta > 0 and c.ou_theta * c.Ts < 1.0, "ou_theta", c.ou_theta,
           f"must be > 0 with ou_theta * Ts < 1 (Ts = {c.Ts})")
    _check(c.ou_sigma >= 0, "ou_sigma", c.ou_sigma, "must be >= 0")
    _check(0.0 <= c.ou_sigma_decay < 1.0, "ou_sigma_decay", c.ou_sigma_decay, "must be in [0, 1)")
    _check(c.ou_sigma_min >= 0, "ou_sigma_min", c.ou_sigma_min, "must be >= 0")
    _check(c.learning_starts >= 0, "learning_starts", c.learning_starts, "must be >= 0")
    _check(c.updates_per_step >= 0, "updates_per_step", c.updates_per_step, "must be >= 0")
    _check(c.actor_final_init >= 0, "actor_final_init", c.actor_final_init, "must be >= 0")
    _check(all(-1.0 <= v <= 1.0 for v in c.initial_action), "initial_action", list(c.initial_action),
           "every entry must be in [-1, 1] (eq 22's normalised action)")
    _check(c.actor_anchor >= 0, "actor_anchor", c.actor_anchor, "must be >= 0")
    _check(c.actor_smoothness >= 0, "actor_smoothness", c.actor_smoothness, "must be >= 0")
    _check(c.actor_warmup >= 0, "actor_warmup", c.actor_warmup, "must be >= 0")
    _check(c.policy_delay >= 1, "policy_delay", c.policy_delay, "must be >= 1")
    _check(c.target_noise >= 0, "target_noise", c.target_noise, "must be >= 0")
    _check(c.target_noise_clip >= 0, "target_noise_clip", c.target_noise_clip, "must be >= 0")
    for name in ("max_episodes", "max_env_steps", "max_wall_s", "checkpoint_every", "keep_checkpoints"):
        _check(getattr(c, name) >= 0, name, getattr(c, name), "must be >= 0 (0 = no limit / off)")
    if c.max_episodes == 0 and c.max_env_steps == 0 and c.max_wall_s == 0:
        raise ConfigError("no budget: set at least one of 'max_episodes', 'max_env_steps', 'max_wall_s' > 0")
    _check(c.select_confidence >= 0, "select_confidence", c.select_confidence, "must be >= 0")
    _check(c.reward_window >= 1, "reward_window", c.reward_window, "must be >= 1")
    if len(c.obs_mean) != len(c.obs_scale):
        raise ConfigError(
            f"'obs_mean' has {len(c.obs_mean)} entries but 'obs_scale' has {len(c.obs_scale)}: "
            "give both or neither"
        )
    for i, s in enumerate(c.obs_scale):
        _check(s != 0.0, f"obs_scale[{i}]", s, "must be non-zero")


def _default_dict() -> dict[str, Any]:
    text = resources.files("quadgen.data").joinpath(artefacts.DEFAULT_TRAIN).read_text()
    return tomllib.loads(text)


def config_from_dict(
    data: dict[str, Any], source: str = "<dict>", base: dict[str, Any] | None = None
) -> TrainConfig:
    """``base`` (default: the shipped TOML) overridden by ``data``; unknown keys refused, then validated."""
    merged = dict(_default_dict() if base is None else base)
    for key, value in data.items():
        if key not in _TYPES:
            raise ConfigError(f"{source}: unknown key '{key}' (valid keys: {', '.join(_TYPES)})")
        merged[key] = value
    missing = [k for k in _TYPES if k not in merged]
    if missing:
        raise ConfigError(f"{source}: missing keys {missing}")
    try:
        return TrainConfig(**{k: merged[k] for k in _TYPES})
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def shipped_configs() -> dict[str, Path]:
    """The training configs shipped with quadgen (``configs/`` of a checkout, or the installed package's
    copy), by name: ``fast`` -> ``.../configs/fast.toml``."""
    folder = configs_dir()
    return {p.stem: p for p in sorted(folder.glob("*.toml"))} if folder.is_dir() else {}


def config_file(name: str | Path) -> Path:
    """The file of a training config named on the command line: a TOML file, or, where no such file
    exists and ``name`` is a bare name, the shipped config of that name (``fast``, ``td3``, ...)."""
    path = Path(name)
    if not path.exists() and path.parent == Path(".") and not path.suffix:
        return shipped_configs().get(path.name, path)
    return path


def load_train_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """The shipped defaults, overridden by the TOML file at ``path`` (or the shipped config of that
    name, :func:`config_file`) and then by ``overrides``."""
    data: dict[str, Any] = {}
    source = "<defaults>"
    if path is not None:
        path = config_file(path)
        source = str(path)
        data = read_toml(path, "training config", ConfigError)
    cfg = config_from_dict(data, source=source)
    if overrides:
        cfg = config_from_dict(overrides, source="<overrides>", base=cfg.to_dict())
    return cfg


def save_train_config(cfg: TrainConfig, path: str | Path) -> None:
    """Write ``cfg`` (atomically) as a TOML file that :func:`load_train_config` reads back to an equal config."""
    write_text(path, tomli_w.dumps(cfg.to_dict()))


def check_device(cfg: TrainConfig) -> None:
    """ConfigError unless this machine has ``cfg.device`` (checked before a run folder is made).

    Kept out of the field validation so that a checkpoint trained on a GPU still loads on a CPU
    machine (``device`` may change on resume)."""
    import torch

    kind = torch.device(cfg.device).type
    if kind == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"'device' = {cfg.device!r}: torch sees no CUDA device on this machine "
                          f"(torch {torch.__version__}); use device = \"cpu\" (or --device cpu)")
    if kind == "mps" and not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
        raise ConfigError(f"'device' = {cfg.device!r}: torch sees no MPS device on this machine; use device = \"cpu\"")
    if kind not in ("cpu", "cuda", "mps"):
        raise ConfigError(f"'device' = {cfg.device!r}: quadgen trains on \"cpu\" or \"cuda\"")


def config_differences(
    a: TrainConfig, b: TrainConfig, ignore: frozenset[str] = frozenset()
) -> dict[str, tuple[Any, Any]]:
    """``{field: (a_value, b_value)}`` for the fields where ``a`` and ``b`` differ, minus ``ignore``."""
    return {
        f.name: (getattr(a, f.name), getattr(b, f.name))
        for f in fields(a)
        if f.name not in ignore and getattr(a, f.name) != getattr(b, f.name)
    }


__all__ = [
    "ConfigError", "TrainConfig", "RESUMABLE_FIELDS", "check_device", "config_file", "config_from_dict",
    "load_train_config", "save_train_config", "config_differences", "shipped_configs",
]
