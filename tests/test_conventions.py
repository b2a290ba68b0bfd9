"""What users of gymnasium, JSON, CSV, matplotlib and command lines expect: registration on import,
strict JSON with units, clean time series, complete help, honest figures, and the paper's figures
printed only beside the paper's task."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadgen.cli import COMMANDS
from tests.helpers import run_cli

ROOT = Path(__file__).resolve().parents[1]



def _strict(text: str):
    """json.loads that refuses NaN and Infinity (as strict parsers do)."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def hop(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("traj") / "hop.csv"
    path.write_text("t,x,y,z,yaw\n0,0,0,0,0\n1,0,0,-1,0\n2,1,0,-1,0\n")
    return path


# -------------------------------------------------------------------------------------- gymnasium


def test_import_quadgen_registers_the_environment_and_check_env_passes():
    """In a fresh interpreter: `import quadgen`, then gym.make; gymnasium's checker passes on what make returns."""
    code = ("import warnings, gymnasium as gym, quadgen\n"
            "from gymnasium.utils.env_checker import check_env\n"
            "env = gym.make('quadgen/GainTuning-v0')\n"
            "with warnings.catch_warnings():\n"
            "    warnings.simplefilter('ignore')\n"
            "    check_env(env.unwrapped)\n"
            "    check_env(env)\n"
            "obs, _ = env.reset(seed=3)\n"
            "obs, r, term, trunc, info = env.step(env.action_space.sample())\n"
            "print(obs.shape, type(r).__name__, term, trunc)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "(12,) float False False"


# ----------------------------------------------------------------------------------- JSON and CSV


def test_evaluate_json_with_one_seed_is_strict_and_has_units(capsys, hop):
    rc, out, _ = run_cli(capsys, ["evaluate", "--trajectory", str(hop), "--json"])
    assert rc == 0
    data = _strict(out)
    assert data["tuned_vs_static_seeds"] == 1 and data["tuned_vs_static_sem_pct"] is None  # was NaN
    assert data["units"]["tuned_rmse"] == "rad" and data["units"]["change_pct"] == "%"
    assert data["paper_task"] is False


def test_simulate_time_series_columns_units_and_the_controller_log(capsys, tmp_path, hop):
    from quadgen.sim.scoring.metrics import read_timeseries_csv

    out = tmp_path / "sim"
    rc, text, _ = run_cli(capsys, ["simulate", "--trajectory", str(hop), "--out", str(out), "--controller-log",
                                "--json"])
    assert rc == 0 and _strict(text)["units"]["rmse"] == "rad"
    lines = (out / "timeseries.csv").read_text().splitlines()
    header = lines[0].split(",")
    for name in ("t_s", "z_m", "vx_m_s", "phi_rad", "p_rad_s", "x_r_m", "err_norm_rad", "phi_r_rad",
                 "theta_r_rad", "T_cmd1_N", "kP1_att_per_s", "kD_att"):
        assert name in header, name
    assert [line.split(",")[0] for line in lines[1:5]] == ["0.0", "0.05", "0.1", "0.15"]  # not 0.15000000000000002
    assert all(len(v) < 24 for line in lines[1:] for v in line.split(","))
    agent = read_timeseries_csv(out / "timeseries.csv")
    ctrl = read_timeseries_csv(out / "timeseries_controller.csv")
    assert agent["t_s"].size == 41 and ctrl["t_s"].size == 800  # 2 s at 20 Hz (+ t = 0) and at 400 Hz
    np.testing.assert_allclose(np.diff(ctrl["t_s"]), 1 / 400, rtol=1e-9)
    # the agent-rate rows are the controller rows at the same times
    for name in ("phi_r_rad", "theta_r_rad", "T_cmd3_N", "kP2_att_per_s", "z_m"):
        np.testing.assert_array_equal(agent[name][:40], ctrl[name][::20], err_msg=name)
    assert np.all(ctrl["T1_N"] >= 0) and set(np.unique(ctrl["saturated"])) <= {0.0, 1.0}
    assert np.max(np.abs(agent["theta_r_rad"])) > 1e-3  # the hop asks for a pitch


# ----------------------------------------------------------------------------------------- help


def _help(capsys, name: str) -> str:
    rc, out, _ = run_cli(capsys, [name, "--help"])
    assert rc == 0, name
    return out


#: The commands of the paper's tool chain (every one of them; commands added later join this list).
TOOL_CHAIN = ("selfcheck", "codegen", "simulate", "train", "evaluate", "export", "sitl", "optimize-gains",
              "linearize", "certify", "run", "robustness", "sweep", "log", "replay", "identify")


def test_the_tool_chain_is_dispatched():
    assert set(TOOL_CHAIN) <= set(COMMANDS)


@pytest.mark.parametrize("name", TOOL_CHAIN)
def test_every_help_is_complete(capsys, name):
    import argparse

    text = _help(capsys, name)
    assert "python -m" not in text and "``" not in text and f"usage: quadgen {name}" in text
    assert "..." not in text.replace("n1,...,n5", "")  # no list that trails off
    description = text.split("\n\n")[1]
    assert description.rstrip().endswith((".", ")")), description  # no sentence cut off
    # every option has a help text (argparse prints nothing after an option without one)
    from quadgen import cli

    captured: list[argparse.ArgumentParser] = []
    real = argparse.ArgumentParser.parse_args

    def spy(self, *a, **k):
        captured.append(self)
        return real(self, *a, **k)

    argparse.ArgumentParser.parse_args = spy
    try:
        run_cli(capsys, [name, "--help"])
    finally:
        argparse.ArgumentParser.parse_args = real
    assert captured, name
    for action in captured[0]._actions:
        assert action.help, (name, action.option_strings or action.dest)
    del cli


def test_scenario_lists_are_complete(capsys):
    from quadgen.sim.conditions.scenarios import scenario_names

    for name in ("simulate", "train", "evaluate", "optimize-gains", "sitl", "export", "run"):
        text = " ".join(_help(capsys, name).split())
        assert ", ".join(scenario_names()) in text, name


def test_version_and_run_help(capsys, monkeypatch):
    from importlib.metadata import version

    rc, out, _ = run_cli(capsys, ["--version"])
    assert rc == 0 and out.strip() == f"quadgen {version('quadgen')}"
    import quadgen.cli as cli

    ran: list[str] = []
    for fn in ("_selfcheck", "_simulate", "_evaluate"):
        monkeypatch.setattr(cli, fn, lambda argv, fn=fn: ran.append(fn) or 0)
    text = _help(capsys, "run")
    assert "usage: quadgen run" in text and not ran  # run's own help, nothing run


def test_run_honours_its_scenario(capsys, monkeypatch, tmp_path):
    import quadgen.cli as cli

    calls: dict[str, list[str]] = {}
    for fn in ("_selfcheck", "_simulate", "_evaluate"):
        monkeypatch.setattr(cli, fn, lambda argv, fn=fn: calls.setdefault(fn, list(argv)) and 0)
    rc, _, _ = run_cli(capsys, ["run", "--scenario", "outdoor", "--seed", "3", "--out", str(tmp_path / "o")])
    assert rc == 0
    for fn in ("_simulate", "_evaluate"):
        argv = calls[fn]
        assert argv[argv.index("--scenario") + 1] == "outdoor" and argv[argv.index("--seed") + 1] == "3"
        assert argv[argv.index("--out") + 1] == str(tmp_path / "o" / fn.strip("_"))


# ---------------------------------------------------------------------------- the paper's figures


def test_paper_lines_only_beside_the_paper_task(capsys, hop, tmp_path):
    rc, out, _ = run_cli(capsys, ["simulate", "--trajectory", str(hop)])
    assert rc == 0 and "paper" not in out.replace("trajectory paper", "")
    rc, out, _ = run_cli(capsys, ["evaluate", "--trajectory", str(hop)])
    assert rc == 0 and "(paper" not in out
    params = tmp_path / "heavy.toml"
    params.write_text("[vehicle]\nm = 1.3\n")
    rc, out, err = run_cli(capsys, ["simulate", "--params", str(params), "--trajectory", str(hop)])
    assert rc == 0 and "(paper" not in out
    rc, out, _ = run_cli(capsys, ["simulate"])
    assert rc == 0 and "(paper, manual gains: 12.75 e-3)" in out


def test_a_parameter_file_says_what_it_left_at_the_paper_values(capsys, tmp_path, hop):
    from quadgen.model.params import load_params

    params = tmp_path / "heavy.toml"
    params.write_text("[vehicle]\nm = 1.3\n[gains]\nkP1_att = 4.2\n")
    out = tmp_path / "sim"
    rc, text, err = run_cli(capsys, ["simulate", "--params", str(params), "--trajectory", str(hop), "--out",
                                  str(out), "--json"])
    assert rc == 0
    assert f"note: {params} sets 2 of" in err and "vehicle.m, gains.kP1_att" in err and "keep the paper's" in err
    record = _strict(text)["params"]
    assert record["set"] == ["vehicle.m", "gains.kP1_att"] and "vehicle.Ixx" in record["defaulted"]
    used = load_params(out / "params_used.toml")
    assert used == load_params(params) and used.vehicle.m == 1.3 and used.vehicle.Ixx == 0.0131


# ---------------------------------------------------------------------------------- agent choice


def test_sitl_export_and_evaluate_fly_the_same_agent_for_a_scenario(capsys, tmp_path, monkeypatch, hop):
    from quadgen.deploy import sitl
    from quadgen.deploy.export import checkpoint_actor, load_actor_arrays
    from quadgen.rl.shipped import shipped_agent

    outdoor = shipped_agent("outdoor")
    assert outdoor.name == "default_agent.pt" and shipped_agent("wind").name == "default_agent.pt"
    flown = {}

    def fake_run_sitl(arrays, params, scenario, **kw):
        flown["arrays"], flown["observation"] = arrays, kw["observation"]
        raise ValueError("stop here")  # reported as one line; the flight itself is tested in test_sitl

    monkeypatch.setattr(sitl, "run_sitl", fake_run_sitl)
    rc, _, err = run_cli(capsys, ["sitl", "--scenario", "outdoor"])
    expected, _ = load_actor_arrays(outdoor)
    assert rc == 2 and "stop here" in err
    assert all(np.array_equal(flown["arrays"][k], expected[k]) for k in expected)
    assert flown["observation"] == checkpoint_actor(outdoor).observation  # the kind it was trained on
    rc, out, _ = run_cli(capsys, ["export", "--scenario", "outdoor", "--out", str(tmp_path / "c")])
    assert rc == 0 and "default_agent.pt" in out
    assert "default_agent.pt" in (tmp_path / "c" / "quadgen_actor.c").read_text()
    rc, out, _ = run_cli(capsys, ["evaluate", "--scenario", "outdoor", "--trajectory", str(hop), "--json"])
    assert rc == 0 and Path(_strict(out)["checkpoint"]).name == "default_agent.pt"


# ------------------------------------------------------------------------------- long work, bounds


def test_optimize_gains_prints_generation_of_total(capsys, tmp_path, hop, monkeypatch):
    rc, _, err = run_cli(capsys, ["optimize-gains", "--popsize", "2", "--max-iter", "1", "--out",
                               str(tmp_path / "g.toml"), "--seed", "1"])
    assert rc == 0 and "generation   1/1" in err
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_long_and_huge_trajectories(capsys, tmp_path, monkeypatch):
    from quadgen.model.params import load_params
    from quadgen.sim.conditions.user_inputs import flight_trajectory
    from quadgen.sim.reference import trajectories

    long = tmp_path / "long.csv"
    long.write_text("t,x,y,z,yaw\n0,0,0,0,0\n900,0,0,-1,0\n")
    flight_trajectory(str(long), load_params())
    assert "lasts 900 s (18000 agent steps), 20 times the paper's" in capsys.readouterr().err
    ten_hours = tmp_path / "ten_hours.csv"
    ten_hours.write_text("t,x,y,z,yaw\n0,0,0,0,0\n36000,0,0,-1,0\n")
    rc, _, err = run_cli(capsys, ["simulate", "--trajectory", str(ten_hours)])
    assert rc == 2 and "ten_hours.csv:3:" in err and "longest flight" in err
    # a large file shows its progress while it is read
    monkeypatch.setattr(trajectories, "_PROGRESS_BYTES", 100)
    big = tmp_path / "big.csv"
    t = np.arange(20_000) * 0.01
    big.write_text("t,x,y,z,yaw\n" + "".join(f"{v:.2f},0,0,{-1 - math.sin(v):.6f},0\n" for v in t))
    traj = trajectories.CsvTrajectory.from_file(big)
    assert traj.duration == pytest.approx(199.99) and "reading" in capsys.readouterr().err


def test_train_budget_flags_reach_the_config(capsys, tmp_path, monkeypatch):
    import quadgen.rl.train_cli as tc

    seen = {}

    def fake_train(env_factory, cfg, out, **kw):
        seen["cfg"] = cfg
        raise KeyboardInterrupt  # stop before any flight of training

    monkeypatch.setattr(tc, "manual_baseline", lambda *a, **k: (-2340.0, 0.0128))
    monkeypatch.setattr(tc, "train", fake_train)
    rc, _, err = run_cli(capsys, ["train", "--episodes", "48", "--max-wall-s", "0", "--out", str(tmp_path / "r")])
    assert rc == 130 and seen["cfg"].max_episodes == 48 and seen["cfg"].max_wall_s == 0.0


# --------------------------------------------------------------------------------------- figures


def test_figures_name_what_was_flown_and_draw_no_offsets():
    from quadgen.sim.scoring import figures

    t = np.arange(1, 101) * 0.05
    flat = np.full((100, 5), 2.0000001)
    fig = figures.gains_figure(t, flat, None, title=figures.title_lines(
        "Figure 7", scenario="outdoor", seed=3, checkpoint="best.pt", static_gains="static_outdoor.toml"),
        reference=[4.0, 2.0, 11.467, 5.4801, 0.81905])
    axes = fig.axes
    assert "scenario outdoor, seed 3, checkpoint best.pt, static gains static_outdoor.toml" in axes[0].get_title()
    for ax in axes:
        fmt = ax.yaxis.get_major_formatter()
        assert fmt.get_useOffset() is False
        lo, hi = ax.get_ylim()
        assert hi - lo > 0.005  # a flat gain is drawn flat, not magnified into a swing
    err = np.abs(np.sin(t)) * 1e-2
    fig = figures.error_norm_figure(t, {"manual": err * 2, "static optimum": err, "RL fine-tuned": err.copy()},
                                    corners=None, title="Figure 6")
    labels = [text.get_text() for text in fig.axes[0].get_legend().get_texts()]
    assert labels[0].startswith("manual: RMSE") and labels[0].endswith(" rad")
    assert "coincides with static optimum" in labels[2] and "coincides" not in labels[1]
    pos = figures.position_figure(t, np.zeros((100, 3)), np.zeros((100, 3)))
    assert [x.get_text() for x in pos.axes[0].get_legend().get_texts()] == ["reference (m)", "vehicle (m)"]
