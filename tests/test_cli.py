"""The command line: JSON keys, bad input gives one clear error (exit 2) and writes nothing."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from quadgen.cli import main
from quadgen.rl.checkpoint import save_policy
from tests.helpers import run_cli

#: The CLI in this process; an argparse exit escaping the dispatcher fails the test.
_run = partial(run_cli, exits=False)


def test_unknown_command_and_help(capsys):
    rc, _, err = _run(capsys, ["fly-me"])
    assert rc == 2 and "valid commands" in err
    rc, out, _ = _run(capsys, ["--help"])
    assert rc == 0 and "simulate" in out and "certify" in out


def test_selfcheck_prints_hover_trim(capsys):
    rc, out, _ = _run(capsys, ["selfcheck"])
    assert rc == 0 and "2.9430 N" in out and "1349.1 us" in out


@pytest.fixture(scope="module")
def short_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("traj") / "hop.csv"
    t = np.linspace(0.0, 4.0, 9)
    rows = "\n".join(f"{ti},0,0,{-min(ti, 2.0) / 2},0" for ti in t)
    path.write_text("t,x,y,z,yaw\n" + rows + "\n")
    return path


def test_simulate_json_keys_and_outputs(capsys, tmp_path, short_csv):
    out_dir = tmp_path / "sim"
    rc, out, _ = _run(capsys, ["simulate", "--trajectory", str(short_csv), "--json", "--out", str(out_dir)])
    assert rc == 0
    data = json.loads(out)
    for key in ("rmse", "max_err", "bin_counts", "reward", "scenario", "trajectory"):
        assert key in data
    assert len(data["bin_counts"]) == 6 and sum(data["bin_counts"]) == 80
    for name in ("timeseries.csv", "error_norm.png", "position.png", "path3d.png"):
        assert (out_dir / name).stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--scenario", "storm"], "valid names"),
        (["--trajectory", "zigzag"], "paper"),
        (["--gains", "missing.toml"], "not found"),
    ],
)
def test_simulate_bad_names_list_valid_ones_and_write_nothing(capsys, tmp_path, argv, needle):
    out_dir = tmp_path / "never"
    rc, _, err = _run(capsys, ["simulate", *argv, "--out", str(out_dir)])
    assert rc == 2 and needle in err
    assert not out_dir.exists()


@pytest.mark.parametrize(
    ("body", "line"),
    [
        ("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,nan,0\n2,0,0,0,0\n", 3),
        ("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n1,0,0,0,0\n", 4),
        ("t,x,y,yaw\n0,0,0,0\n1,0,0,0\n", 1),
    ],
)
def test_simulate_bad_csv_names_the_line(capsys, tmp_path, body, line):
    path = tmp_path / "bad.csv"
    path.write_text(body)
    out_dir = tmp_path / "never"
    rc, _, err = _run(capsys, ["simulate", "--trajectory", str(path), "--out", str(out_dir)])
    assert rc == 2 and f"bad.csv:{line}:" in err, err  # file:line: as compilers print it
    assert not out_dir.exists()


def test_bad_gains_file_names_the_field(capsys, tmp_path):
    path = tmp_path / "g.toml"
    path.write_text("[gains]\nkP2_att = -3.0\n")
    rc, _, err = _run(capsys, ["simulate", "--gains", str(path)])
    assert rc == 2 and "gains.kP2_att" in err


def _untrained_policy(tmp_path):
    """A policy-only checkpoint of a freshly initialised actor (actions near 0, the manual gains)."""
    from quadgen.rl.checkpoint import save_checkpoint
    from quadgen.rl.config import load_train_config
    from quadgen.rl.networks import Actor

    actor = Actor(np.zeros(12), np.ones(12))
    full = tmp_path / "full.pt"
    save_checkpoint(full, {"agent": {"actor": actor.state_dict()}, "config": load_train_config().to_dict(),
                           "act_dim": 5})
    return save_policy(full, tmp_path / "policy.pt")


def test_evaluate_json_keys(capsys, tmp_path):
    traj = tmp_path / "dash.csv"
    traj.write_text("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,-1,0\n3,2,1,-1,0\n4,2,1,-1,0\n")
    policy = _untrained_policy(tmp_path)
    rc, out, _ = _run(capsys, ["evaluate", str(policy), "--trajectory", str(traj), "--json",
                               "--static", "none"])
    assert rc == 0
    data = json.loads(out)
    for key in ("manual_rmse", "tuned_rmse", "change_pct", "scenario"):
        assert key in data
    assert np.isfinite(data["change_pct"])


def test_evaluate_refuses_a_corrupt_checkpoint(capsys, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    rc, _, err = _run(capsys, ["evaluate", str(bad)])
    assert rc == 2 and "bad.pt" in err


def test_train_cli_refuses_init_gains_outside_the_box(tmp_path, capsys):
    from quadgen.model import layout
    from quadgen.model.params import load_params

    manual = load_params().gains
    bad = tmp_path / "bad.toml"  # a complete gains file (every gain of the paper's controller), kP1_att far out
    bad.write_text("[gains]\n" + "".join(f"{n} = {100.0 if n == 'kP1_att' else getattr(manual, n)!r}\n"
                                         for n in layout.GAINS if n not in layout.INTEGRAL_GAINS))
    assert main(["train", "--init-gains", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert "outside the" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_train_cli_refuses_zero_selection_flights(tmp_path, capsys):
    rc = main(["train", "--eval-seeds", "0", "--out", str(tmp_path / "run")])  # argparse's error: one line, exit 2
    assert rc == 2 and "--eval-seeds: 0: must be at least 1" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_evaluate_compares_rl_with_the_static_optimum(capsys, tmp_path):
    """With static gains, the JSON and the table also give the RL change against the static optimum."""
    traj = tmp_path / "hop.csv"
    traj.write_text("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,-1,0\n2,1,0,-1,0\n")
    policy = _untrained_policy(tmp_path)
    rc, out, _ = _run(capsys, ["evaluate", str(policy), "--trajectory", str(traj), "--json"])
    assert rc == 0
    data = json.loads(out)
    assert data["tuned_vs_static_pct"] == pytest.approx((data["tuned_rmse"] / data["static_rmse"] - 1) * 100)
    rc, out, _ = _run(capsys, ["evaluate", str(policy), "--trajectory", str(traj)])
    assert rc == 0 and "RL fine-tuned vs static optimum:" in out



def test_evaluate_gives_the_paired_per_seed_change(capsys, tmp_path):
    """Over several seeds, evaluate reports each seed's RMSE and the paired change vs the static optimum."""
    traj = tmp_path / "hop.csv"
    traj.write_text("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,-1,0\n2,1,0,-1,0\n")
    policy = _untrained_policy(tmp_path)
    rc, out, _ = _run(capsys, ["evaluate", str(policy), "--trajectory", str(traj), "--scenario", "outdoor",
                               "--seeds", "3", "--json"])
    assert rc == 0
    data = json.loads(out)
    tuned, static = np.array(data["per_seed_rmse"]["tuned"]), np.array(data["per_seed_rmse"]["static"])
    assert tuned.shape == static.shape == (3,) and data["tuned_rmse"] == pytest.approx(tuned.mean())
    d = (tuned / static - 1) * 100
    assert data["tuned_vs_static_mean_pct"] == pytest.approx(d.mean())
    assert data["tuned_vs_static_sem_pct"] == pytest.approx(d.std(ddof=1) / np.sqrt(3))
    assert data["tuned_vs_static_wins"] == int((d < 0).sum()) and data["tuned_vs_static_seeds"] == 3


def test_evaluate_without_checkpoint_takes_the_one_default_agent(capsys, tmp_path):
    """`quadgen evaluate` flies the one shipped default agent whatever the scenario (the outdoor agent
    is an extra, flown only when named)."""
    traj = tmp_path / "hop.csv"
    traj.write_text("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,-1,0\n2,1,0,-1,0\n")
    for scenario, name in (("outdoor", "default_agent.pt"), ("nominal", "default_agent.pt")):
        rc, out, _ = _run(capsys, ["evaluate", "--scenario", scenario, "--trajectory", str(traj), "--json"])
        assert rc == 0 and Path(json.loads(out)["checkpoint"]).name == name


@pytest.mark.parametrize("cpus", [1, 2])
def test_train_cli_notes_more_torch_threads_than_cpus(tmp_path, capsys, monkeypatch, cpus):
    """The default torch_threads = 2 on a process that may use one CPU: a note, and the run goes on."""
    import quadgen.rl.train_cli as train_cli

    monkeypatch.setattr(train_cli, "_available_cpus", lambda: cpus)
    rc, _, err = _run(capsys, ["train", "--episodes", "16", "--max-wall-s", "1", "--no-progress",
                               "--out", str(tmp_path / "run")])
    assert rc == 0 and (tmp_path / "run" / "last.pt").is_file()
    assert ("torch_threads = 2 but this process may use 1 CPU" in err) == (cpus == 1)
