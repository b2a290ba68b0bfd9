"""Checkpoint files: atomic writes, round trips, clear errors for corrupt or foreign files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from quadgen.rl import CheckpointError, DDPGAgent, TrainConfig, load_checkpoint, save_checkpoint
from quadgen.rl.checkpoint import FORMAT, load_actor, publish_last


def make_agent(seed: int = 0, **kw: object) -> DDPGAgent:
    torch.manual_seed(seed)
    return DDPGAgent(TrainConfig(batch_size=32, buffer_size=1000, **kw), np.zeros(12), np.ones(12))


def batch(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"obs": rng.normal(size=(32, 12)), "act": rng.uniform(-1, 1, (32, 5)), "rew": rng.normal(size=32),
            "next_obs": rng.normal(size=(32, 12)), "done": np.zeros(32)}


def test_agent_round_trip_continues_identically(tmp_path: Path) -> None:
    a = make_agent(algorithm="td3")
    for k in range(3):
        a.update(batch(k))
    path = save_checkpoint(tmp_path / "c.pt", {"agent": a.state_dict(), "act_dim": 5, "config": {}})
    x = torch.randn(4, 12)
    with torch.no_grad():
        assert torch.equal(load_actor(path)(x), a.actor(x))
    data = load_checkpoint(path)
    assert data["format"] == FORMAT
    b = make_agent(seed=99, algorithm="td3")
    b.load_state_dict(data["agent"])
    torch.manual_seed(5)
    la = a.update(batch(9))
    torch.manual_seed(5)
    lb = b.update(batch(9))
    assert la == lb
    assert all(torch.equal(x, y) for x, y in zip(a.actor.state_dict().values(), b.actor.state_dict().values(),
                                                 strict=True))


def test_corrupt_and_foreign_files_raise_checkpoint_error(tmp_path: Path) -> None:
    good = save_checkpoint(tmp_path / "good.pt", {"agent": make_agent().state_dict()})
    raw = good.read_bytes()
    cases = {
        "truncated.pt": raw[: len(raw) // 2],
        "garbage.pt": b"this is not a checkpoint",
        "empty.pt": b"",
    }
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(CheckpointError, match=rf"{name}: unreadable"):
            load_checkpoint(tmp_path / name)
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match=r"foreign\.pt: not a quadgen training checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    torch.save({"format": FORMAT, "format_version": 99}, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match=r"future\.pt: format version 99"):
        load_checkpoint(tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match=r"missing\.pt: no such file"):
        load_checkpoint(tmp_path / "missing.pt")


def test_wrong_network_shapes_are_named() -> None:
    small = DDPGAgent(TrainConfig(), np.zeros(8), np.ones(8))
    with pytest.raises(ValueError, match=r"actor: 'obs_mean' has shape \(8,\), this network needs \(12,\)"):
        make_agent().load_state_dict(small.state_dict())


def test_failed_save_keeps_previous_last(tmp_path: Path) -> None:
    first = save_checkpoint(tmp_path / "ckpt_000001.pt", {"n": 1})
    last = publish_last(first, tmp_path)
    with pytest.raises(CheckpointError, match=r"last\.pt: save failed"):
        save_checkpoint(last, {"n": 2, "bad": lambda: None})     # not picklable: torch.save fails midway
    assert load_checkpoint(last)["n"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt_000001.pt", "last.pt"]   # no temp left
    second = save_checkpoint(tmp_path / "ckpt_000002.pt", {"n": 2})
    publish_last(second, tmp_path)
    assert load_checkpoint(last)["n"] == 2 and load_checkpoint(first)["n"] == 1
