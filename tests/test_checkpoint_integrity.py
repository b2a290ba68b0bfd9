"""Nothing corrupted is exported, shipped or flown: the integrity chain of a checkpoint.

The case of the issue: a copy of the shipped ``default_agent.pt`` with 2,000 bytes in its middle
XORed with 0x5a loaded, exported weights like 2.4e24 and replaced the shipped agent with exit 0.
Every command that reads a checkpoint now refuses it with one line and exit status 2; so does a
checkpoint whose tensor was altered and saved again (its digest no longer matches), one with a NaN
weight and one with weights far beyond anything training makes.  ``--ship`` is all-or-nothing:
``quadgen/data`` and ``generated/`` are byte-for-byte what they were when it refuses or fails.
A damaged ``last.pt`` names the intact numbered checkpoints beside it, and ``--resume-from``
continues the run from a chosen one.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from quadgen.cli import main
from quadgen.codegen import actor_weights
from quadgen.codegen.paths import DATA, ROOT, generated_dir
from quadgen.deploy import export, export_cli
from quadgen.deploy.envelope import envelope_path, save_envelope
from quadgen.rl import checkpoint as ck
from quadgen.rl.checkpoint import FORMAT, FORMAT_VERSION, CheckpointError, load_actor, load_checkpoint
from quadgen.rl.networks import Actor
from quadgen.rl.train import train
from tests.test_rl_train import ToyTrackingVecEnv, read_rows, small_cfg

SHIPPED = ("default_agent.pt", "agent_outdoor.pt")


def _tree(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and "__pycache__" not in p.parts}


def _cli(capsys, argv: list[str]) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    return rc, capsys.readouterr().err


def _one_error_line(err: str, command: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"quadgen {command}: error: "), err
    assert "Traceback" not in err
    return lines[0]


def _xor_middle(src: Path, dst: Path, n: int = 2000, key: int = 0x5A) -> Path:
    """The issue's corruption: ``n`` bytes in the middle of a copy of ``src`` XORed with ``key``."""
    raw = bytearray(src.read_bytes())
    start = len(raw) // 2 - n // 2
    for i in range(start, start + n):
        raw[i] ^= key
    dst.write_bytes(bytes(raw))
    return dst


def _policy(path: Path, actor: Actor, **extra) -> Path:
    return ck.save_checkpoint(path, {"agent": {"actor": actor.state_dict()}, "config": {}, "act_dim": 5, **extra})


def _legacy(path: Path, actor: Actor) -> Path:
    """A checkpoint as quadgen wrote them before the digest: the format tag, no integrity record."""
    torch.save({"format": FORMAT, "format_version": FORMAT_VERSION, "agent": {"actor": actor.state_dict()},
                "config": {}, "act_dim": 5}, path)
    return path


def _actor(seed: int = 3) -> Actor:
    torch.manual_seed(seed)
    return Actor(np.zeros(12), np.ones(12), final_init=0.0)


@pytest.fixture
def corrupted(tmp_path) -> Path:
    """The issue's file: a corrupted copy of the shipped default agent, its envelope beside it."""
    bad = _xor_middle(DATA / "default_agent.pt", tmp_path / "bad.pt")
    shutil.copyfile(envelope_path(DATA / "default_agent.pt"), envelope_path(bad))
    return bad


@pytest.fixture
def shipped_copy(tmp_path, monkeypatch) -> tuple[Path, Path]:
    """quadgen/data and generated/ copied, and --ship pointed at the copies (the checkout stays as it is)."""
    data, gen = tmp_path / "data", tmp_path / "generated"
    shutil.copytree(DATA, data, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(generated_dir(), gen)
    monkeypatch.setattr(export, "DATA", data)
    monkeypatch.setenv("QUADGEN_GENERATED_DIR", str(gen))
    return data, gen


# ------------------------------------------------------------------------- the corrupted copy

#: Every command that reads a checkpoint a user names: argv with {P} for it, {T} for a scratch folder.
COMMANDS = [
    ("export", ["export", "{P}", "--out", "{T}/set"]),
    ("export", ["export", "{P}", "--ship"]),
    ("evaluate", ["evaluate", "{P}", "--out", "{T}/eval"]),
    ("sitl", ["sitl", "{P}"]),
    ("robustness", ["robustness", "{P}", "--quick", "--out", "{T}/rob"]),
    ("replay", ["replay", "{T}/flight.ulg", "{P}"]),
    ("train", ["train", "--resume-from", "{P}", "--no-progress"]),
]


@pytest.mark.parametrize(("command", "argv"), COMMANDS, ids=[" ".join(a[:3:2]) for _, a in COMMANDS])
def test_the_corrupted_copy_is_refused_by_every_command(capsys, tmp_path, corrupted, shipped_copy, command, argv):
    data, gen = shipped_copy
    before = {"data": _tree(data), "generated": _tree(gen), "real data": _tree(DATA),
              "real generated": _tree(ROOT / "generated")}
    scratch = tmp_path / "scratch"
    rc, err = _cli(capsys, [a.format(P=corrupted, T=scratch) for a in argv])
    assert rc == 2, err
    line = _one_error_line(err, command)
    assert "bad.pt: " in line and "corrupted" in line.split("bad.pt", 1)[1], line  # (the folder's name says it too)
    after = {"data": _tree(data), "generated": _tree(gen), "real data": _tree(DATA),
             "real generated": _tree(ROOT / "generated")}
    assert after == before
    assert not scratch.exists()


def test_the_digest_alone_catches_the_corrupted_copy(corrupted):
    """Past the archive's CRC-32s (torch itself reads them without checking), the digest of the tensors
    still refuses the file: the two checks do not depend on each other."""
    assert ck.archive_problem(corrupted) is not None
    data = torch.load(corrupted, map_location="cpu", weights_only=False)  # what quadgen read before
    with pytest.raises(CheckpointError, match="digest"):
        ck.verify_integrity(data, corrupted)


# ----------------------------------------------------------------------- altered, NaN, implausible


def test_a_tensor_altered_and_saved_again_is_refused(capsys, tmp_path):
    good = _policy(tmp_path / "good.pt", _actor())
    assert ck.archive_problem(good) is None
    data = torch.load(good, map_location="cpu", weights_only=False)
    data["agent"]["actor"]["fc2.weight"][3, 4] += 0.01  # a plausible value: only the digest can tell
    torch.save(data, tmp_path / "altered.pt")  # a valid archive with the old integrity record
    with pytest.raises(CheckpointError, match=r"altered\.pt: .*digest"):
        load_checkpoint(tmp_path / "altered.pt")
    rc, err = _cli(capsys, ["evaluate", str(tmp_path / "altered.pt"), "--out", str(tmp_path / "o")])
    assert rc == 2 and "digest" in _one_error_line(err, "evaluate")
    # what the digest covers besides tensors: the observation kind the actor flies on
    data = torch.load(good, map_location="cpu", weights_only=False)
    data["config"] = {"observation": "tracking"}
    torch.save(data, tmp_path / "kind.pt")
    with pytest.raises(CheckpointError, match="digest"):
        load_checkpoint(tmp_path / "kind.pt")
    assert np.array_equal(load_actor(good).export_arrays()["W2"], _actor().export_arrays()["W2"])


@pytest.mark.parametrize(("value", "needle"), [(float("nan"), "NaN"), (float("inf"), "NaN or infinite"),
                                               (2.41777439e24, "plausible")])
def test_non_finite_or_implausible_weights_are_refused(capsys, tmp_path, value, needle):
    actor = _actor()
    with torch.no_grad():
        actor.fc2.weight[5, 7] = value
    path = _policy(tmp_path / "weird.pt", actor)  # a valid digest over a bad weight
    with pytest.raises(CheckpointError, match=needle):
        load_actor(path)
    for argv, command in (([str(path), "--out", str(tmp_path / "set")], "export"), ([str(path)], "sitl")):
        rc, err = _cli(capsys, [command, *argv])
        assert rc == 2 and "weird.pt" in _one_error_line(err, command), err
    assert not (tmp_path / "set").exists()


def test_a_checkpoint_from_before_the_digest(capsys, tmp_path, shipped_copy):
    """Accepted where it only flies (after the archive and plausibility checks, with a note), refused by
    --ship; ``export --seal`` writes a copy with its digest, which --ship then takes."""
    old = _legacy(tmp_path / "old.pt", _actor())
    save_envelope(old, {"center": np.zeros(12), "halfwidth": np.ones(12)})
    actor = load_actor(old)
    assert np.array_equal(actor.export_arrays()["W1"], _actor().export_arrays()["W1"])
    assert "note: " in capsys.readouterr().err
    data, gen = shipped_copy
    before = (_tree(data), _tree(gen))
    rc, err = _cli(capsys, ["export", str(old), "--ship"])
    assert rc == 2 and "digest" in _one_error_line(err, "export") and "--seal" in err
    assert (_tree(data), _tree(gen)) == before
    sealed = tmp_path / "sealed.pt"
    rc, err = _cli(capsys, ["export", str(old), "--seal", str(sealed)])
    assert rc == 0, err
    assert load_checkpoint(sealed, require_digest=True)["envelope"] == json.loads(envelope_path(old).read_text())
    assert envelope_path(sealed).read_bytes() == envelope_path(old).read_bytes()
    rc, err = _cli(capsys, ["export", str(sealed), "--ship"])
    assert rc == 0, err
    assert (data / "default_agent.pt").read_bytes() == sealed.read_bytes()
    # a legacy file with a wrecked weight is refused by the plausibility check alone
    wrecked = _actor()
    with torch.no_grad():
        wrecked.fc1.bias[0] = 3.0e30
    _legacy(tmp_path / "wrecked.pt", wrecked)
    rc, err = _cli(capsys, ["evaluate", str(tmp_path / "wrecked.pt"), "--out", str(tmp_path / "o")])
    assert rc == 2 and "plausible" in [line for line in err.splitlines() if "error" in line][0]


def test_a_replaced_envelope_is_refused(capsys, tmp_path):
    """A checkpoint that carries its envelope refuses a different one beside it."""
    old = _legacy(tmp_path / "a.pt", _actor())
    save_envelope(old, {"center": np.zeros(12), "halfwidth": np.ones(12)})
    sealed = tmp_path / "b.pt"
    assert _cli(capsys, ["export", str(old), "--seal", str(sealed)])[0] == 0
    save_envelope(sealed, {"center": np.zeros(12), "halfwidth": np.full(12, 50.0)})
    for argv, command in (([str(sealed), "--out", str(tmp_path / "set")], "export"),
                          ([str(sealed), "--out", str(tmp_path / "o")], "evaluate")):
        rc, err = _cli(capsys, [command, *argv])
        assert rc == 2 and "envelope" in _one_error_line(err, command), err


# -------------------------------------------------------------------------- the shipped agents


@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_checkpoints_carry_their_digest_and_envelope(name):
    data = load_checkpoint(DATA / name, require_digest=True)
    assert data["envelope"] == json.loads(envelope_path(DATA / name).read_text())
    record = data[ck.INTEGRITY]
    from quadgen.io.digest import arrays_digest
    assert record["actor_sha256"] == arrays_digest(load_actor(DATA / name).export_arrays())


def test_the_shipped_weights_belong_to_the_sealed_agent():
    weights = actor_weights.shipped_weights()
    assert weights is not None and weights.source == "quadgen/data/default_agent.pt"
    arrays = load_actor(DATA / "default_agent.pt").export_arrays()
    for key, value in arrays.items():
        assert np.array_equal(weights.arrays[key].view(np.uint32), value.view(np.uint32)), key


# ------------------------------------------------------------------------- --ship all-or-nothing


def test_a_failure_while_shipping_puts_every_file_back(tmp_path, shipped_copy, monkeypatch):
    data, gen = shipped_copy
    actor = _actor(seed=11)
    new = _policy(tmp_path / "new.pt", actor)
    save_envelope(new, {"center": np.zeros(12), "halfwidth": np.ones(12)})
    before = (_tree(data), _tree(gen))
    real_write = export.write

    def write_then_fail(files, out_dir):
        first = dict(list(files.items())[:3])
        real_write({k: v + "/* changed */\n" for k, v in first.items()}, out_dir)
        raise OSError(28, "No space left on device", str(out_dir / next(iter(first))))

    monkeypatch.setattr(export, "write", write_then_fail)
    with pytest.raises(OSError):
        export.ship_agent(new)
    assert (_tree(data), _tree(gen)) == before
    monkeypatch.setattr(export, "write", real_write)
    res = export.ship_agent(new)
    assert (data / "default_agent.pt").read_bytes() == new.read_bytes() and res.generated_changed


# ------------------------------------------------------------------------ resuming a damaged run


def _truncate_over(path: Path) -> None:
    """``path`` replaced by the first half of its bytes (a copy that did not finish), new inode."""
    raw = path.read_bytes()
    tmp = path.with_name(path.name + ".partial")
    tmp.write_bytes(raw[: len(raw) // 2])
    os.replace(tmp, path)


def test_a_truncated_last_pt_names_the_intact_checkpoints(capsys, tmp_path):
    out = tmp_path / "run"
    train(ToyTrackingVecEnv, small_cfg(max_episodes=6, checkpoint_every=2), out, progress=False)
    _truncate_over(out / "last.pt")
    (out / "ckpt_000006.pt").write_bytes(b"")  # the newest numbered one is damaged too
    rc, err = _cli(capsys, ["train", "--resume", "--out", str(out), "--no-progress"])
    line = _one_error_line(err, "train")
    assert rc == 2 and "last.pt" in line and "truncated" in line and "miniz" not in line, line
    assert "ckpt_000004.pt" in line and "ckpt_000006.pt" not in line and "--resume-from" in line, line


def test_resume_from_a_chosen_checkpoint_continues_exactly(tmp_path):
    out, twin = tmp_path / "run", tmp_path / "twin"
    train(ToyTrackingVecEnv, small_cfg(max_episodes=8, checkpoint_every=2), out, progress=False)
    shutil.copytree(out, twin)
    _truncate_over(out / "last.pt")
    with pytest.raises(CheckpointError, match="truncated.*ckpt_000008.pt"):
        train(ToyTrackingVecEnv, small_cfg(max_episodes=8, checkpoint_every=2), out, progress=False, resume=True)
    res = train(ToyTrackingVecEnv, small_cfg(max_episodes=8, checkpoint_every=2), out, progress=False,
                resume=True, resume_from=out / "ckpt_000004.pt")
    assert res.episodes == 8
    assert [int(r["episode"]) for r in read_rows(out)] == list(range(1, 9))
    got, want = load_checkpoint(out / "last.pt"), load_checkpoint(twin / "last.pt")
    for key, value in want["agent"]["actor"].items():  # the same run as the one never damaged
        assert torch.equal(got["agent"]["actor"][key], value), key


def test_resume_from_on_the_command_line(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _cli(capsys, ["train", "--out", "run", "--max-wall-s", "1", "--no-progress"])[0] == 0
    run = tmp_path / "run"
    newest = sorted(run.glob("ckpt_*.pt"))[-1]
    _truncate_over(run / "last.pt")
    rc, err = _cli(capsys, ["train", "--resume", "--out", "run", "--max-wall-s", "2", "--no-progress"])
    assert rc == 2 and f"--resume-from {Path('run') / newest.name}" in err, err
    rc, err = _cli(capsys, ["train", "--resume-from", str(Path("run") / newest.name), "--force"])
    assert rc == 2 and "--force" in _one_error_line(err, "train")
    rc, err = _cli(capsys, ["train", "--resume-from", str(Path("run") / newest.name), "--out", "elsewhere"])
    assert rc == 2 and "elsewhere" in _one_error_line(err, "train")
    rc, err = _cli(capsys, ["train", "--resume-from", str(Path("run") / newest.name), "--max-wall-s", "2",
                            "--no-progress"])
    assert rc == 0, err
    assert f"from {newest.name}" in err
    assert load_checkpoint(run / "last.pt")["loop"]["wall_s"] >= 2.0


# ----------------------------------------------------------------------------- export's own errors


def test_missing_templates_are_one_proper_line(capsys, tmp_path, monkeypatch):
    from quadgen.codegen import paths

    good = _policy(tmp_path / "good.pt", _actor())
    monkeypatch.setattr(paths, "TEMPLATES", tmp_path / "no-templates")
    assert export_cli.export_main([str(good), "--out", str(tmp_path / "set")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadgen export: error: templates not found at ") and err.count("\n") == 1, err
    assert "error: :" not in err
