"""Training configuration: shipped defaults = table 5, unknown keys refused, errors name field and value."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from quadgen.rl import ConfigError, TrainConfig, load_train_config, save_train_config


def test_shipped_toml_equals_dataclass_defaults_and_table5() -> None:
    cfg = load_train_config()
    assert cfg == TrainConfig()
    table5 = (cfg.Ts, cfg.gamma, cfg.actor_lr, cfg.critic_lr, cfg.l2, cfg.adam_eps, cfg.batch_size,
              cfg.buffer_size)
    assert table5 == (0.05, 0.99, 1e-3, 1e-3, 1e-5, 1e-8, 1024, 1_000_000)
    assert (cfg.tau, cfg.ou_theta, cfg.ou_sigma, cfg.ou_mu) == (1e-3, 0.15, 0.3, 0.0)   # MATLAB defaults
    assert cfg.algorithm == "ddpg" and cfg.num_envs == 16 and cfg.torch_threads == 2


def test_user_file_overrides_subset_and_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "t.toml"
    path.write_text('algorithm = "td3"\ngamma = 0.95\nobs_mean = [0, 1]\nobs_scale = [1, 2]\n')
    cfg = load_train_config(path, overrides={"seed": 7})
    assert (cfg.algorithm, cfg.gamma, cfg.seed, cfg.obs_scale) == ("td3", 0.95, 7, (1.0, 2.0))
    assert cfg.batch_size == 1024
    save_train_config(cfg, tmp_path / "back.toml")
    assert load_train_config(tmp_path / "back.toml") == cfg


@pytest.mark.parametrize(
    ("overrides", "pattern"),
    [
        ({"gamma": 1.5}, r"'gamma' = 1\.5"),
        ({"algorithm": "sac"}, r"'algorithm' = 'sac'"),
        ({"batch_size": 0}, r"'batch_size' = 0"),
        ({"batch_size": 2.5}, r"'batch_size' must be an integer, got 2\.5"),
        ({"num_envs": True}, r"'num_envs' must be an integer"),
        ({"buffer_size": 100}, r"'buffer_size' = 100: must be >= batch_size"),
        ({"tau": 0.0}, r"'tau' = 0\.0"),
        ({"actor_lr": -1e-3}, r"'actor_lr' = -0\.001"),
        ({"device": "toaster"}, r"'device' = 'toaster'"),
        ({"ou_theta": 30.0}, r"'ou_theta' = 30\.0"),
        ({"max_episodes": 0, "max_wall_s": 0.0}, r"no budget"),
        ({"obs_mean": [0.0]}, r"'obs_mean' has 1 entries but 'obs_scale' has 0"),
        ({"obs_mean": [0.0], "obs_scale": [0.0]}, r"'obs_scale\[0\]' = 0\.0"),
        ({"obs_scale": ["a"], "obs_mean": [1]}, r"'obs_scale\[0\]' must be a finite number, got 'a'"),
        ({"learing_starts": 5}, r"unknown key 'learing_starts'"),
        ({"initial_action": [0.0, 1.5, 0.0, 0.0, 0.0]}, r"'initial_action' = \[0\.0, 1\.5.*must be in \[-1, 1\]"),
        ({"actor_warmup": -1}, r"'actor_warmup' = -1"),
    ],
)
def test_validation_errors_name_field_and_value(overrides: dict, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_train_config(overrides=overrides)


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_train_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("gamma = = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_train_config(bad)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("foo = 1")
    with pytest.raises(ConfigError, match=r"unknown\.toml: unknown key 'foo'"):
        load_train_config(unknown)


def test_direct_construction_is_validated_and_frozen() -> None:
    with pytest.raises(ConfigError, match="'l2' = -1.0"):
        TrainConfig(l2=-1)
    cfg = TrainConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.gamma = 0.5  # type: ignore[misc]
    assert cfg.replace(gamma=0.5).gamma == 0.5
    assert TrainConfig(batch_size=4096).effective_learning_starts == 4096


def test_every_shipped_config_loads() -> None:
    """The recipes in configs/ are valid configurations (unknown keys or bad values would be refused)."""
    from pathlib import Path

    from quadgen.rl.config import load_train_config

    paths = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.toml"))
    assert paths
    loaded = {p.stem: load_train_config(p) for p in paths}
    anchored = loaded["ddpg_anchored"]
    assert (anchored.algorithm, anchored.actor_anchor, anchored.ou_sigma, anchored.select_confidence) == (
        "ddpg", 20.0, 0.1, 2.0)


def test_anchor_and_selection_confidence_must_not_be_negative() -> None:
    with pytest.raises(ConfigError, match="'actor_anchor' = -1.0: must be >= 0"):
        TrainConfig(actor_anchor=-1)
    with pytest.raises(ConfigError, match="'select_confidence' = -0.5: must be >= 0"):
        TrainConfig(select_confidence=-0.5)
