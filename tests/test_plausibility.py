"""The plausible envelope (docs/plausibility.md): absurd but finite inputs are refused where they enter
(one line, exit 2, nothing written) unless ``--force``, and a flight that leaves the flight envelope is
reported as diverged (text, JSON, exit status 3), never as a plausible figure."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from quadgen.model import layout
from quadgen.model.params import load_params
from tests.helpers import run_cli

ROOT = Path(__file__).resolve().parents[1]
MANUAL = load_params().gains
#: The documented exit status of a command whose flight diverged (docs/plausibility.md).
EXIT_DIVERGED = 3



def _error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("note: ")]
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in err, err
    return lines[0]


def _gains_file(path: Path, **changes: float) -> Path:
    """A complete gains file of the paper's controller (the ten gains of table 4) with ``changes``."""
    values = {n: getattr(MANUAL, n) for n in layout.GAINS if n not in layout.INTEGRAL_GAINS}
    values.update(changes)
    path.write_text("[gains]\n" + "".join(f"{k} = {v!r}\n" for k, v in values.items()))
    return path


@pytest.fixture(scope="module")
def hop(tmp_path_factory):
    """A 6 s take-off and hop: kP1_att = 1e300 flips the vehicle on it (at t = 3.5 s)."""
    path = tmp_path_factory.mktemp("traj") / "hop.csv"
    path.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n4,1.5,0.5,-1.2,0.4\n6,1.5,0.5,-1.2,0.4\n")
    return str(path)


@pytest.fixture(scope="module")
def storm(tmp_path_factory):
    path = tmp_path_factory.mktemp("scen") / "storm.toml"
    path.write_text("drag = true\nmean_wind = true\nmean_wind_ned = [0.0, 1e6, 0.0]\n")
    return str(path)


# ------------------------------------------------------------------------------------------ the docs


def test_docs_hold_the_envelope_table_of_the_code():
    from quadgen.model import plausibility
    from quadgen.sim.engine import divergence

    assert divergence.EXIT_DIVERGED == EXIT_DIVERGED
    text = (ROOT / "docs" / "plausibility.md").read_text()
    m = re.search(r"<!-- envelope: [^>]*-->\n(.*?)<!-- end envelope -->", text, re.S)
    assert m, "docs/plausibility.md lost its envelope markers"
    assert m.group(1) == plausibility.envelope_markdown(), \
        "docs/plausibility.md: paste quadgen.model.plausibility.envelope_markdown() between the markers"


def test_the_shipped_inputs_lie_inside_the_envelope():
    from quadgen.model import plausibility
    from quadgen.model.params import CONTROLLERS, load_controller
    from quadgen.rl.shipped import shipped_static
    from quadgen.sim.conditions.gains_file import load_gains
    from quadgen.sim.conditions.scenarios import get_scenario, scenario_names

    params = load_params()
    for name in scenario_names():
        assert plausibility.scenario_violations(get_scenario(name), params) == [], name
    for name in CONTROLLERS:
        assert plausibility.params_violations(load_controller(name)) == [], name
    for name in ("nominal", "outdoor", "matrix"):
        path = shipped_static(name)
        assert plausibility.gains_violations(load_gains(path, params), params) == [], path
    gains_px4 = ROOT / "quadgen" / "data" / "gains_px4.toml"
    assert plausibility.gains_violations(load_gains(gains_px4, params), params) == []


# --------------------------------------------------------------------- absurd inputs are refused


def test_simulate_refuses_a_wind_of_1e6_and_with_force_reports_the_divergence(capsys, tmp_path, storm):
    """Was: exit 0 and RMSE 8.50e-3 rad (better than nominal) with the vehicle 3.8e7 m away."""
    out = tmp_path / "never"
    rc, _, err = run_cli(capsys, ["simulate", "--scenario", storm, "--out", str(out)])
    line = _error_line(err)
    assert rc == 2 and "mean wind 1e+06 m/s" in line and "--force" in line, line
    assert not out.exists()
    rc, stdout, err = run_cli(capsys, ["simulate", "--scenario", storm, "--force", "--json"])
    assert rc == EXIT_DIVERGED, err
    data = json.loads(stdout)
    assert data["rmse"] is None and data["max_err"] is None
    assert data["diverged"]["t_s"] == pytest.approx(0.05) and "speed" in data["diverged"]["reason"]
    assert "flown anyway: --force" in err and "diverged at t = 0.05 s" in err


def test_simulate_refuses_gains_outside_the_box_and_with_force_says_the_vehicle_flipped(capsys, tmp_path, hop):
    """Was: kP1_att = 1e300 flew (the vehicle flipped, phi -5.6 rad) with exit 0."""
    g = _gains_file(tmp_path / "wild.toml", kP1_att=1e300)
    rc, _, err = run_cli(capsys, ["simulate", "--gains", str(g), "--trajectory", hop])
    line = _error_line(err)
    assert rc == 2 and "kP1_att" in line and "outside the gain law's box" in line, line
    rc, stdout, err = run_cli(capsys, ["simulate", "--gains", str(g), "--trajectory", hop, "--force"])
    assert rc == EXIT_DIVERGED
    assert "diverged at t = 3.50 s (tilt" in stdout and "RMSE" not in stdout, stdout


def test_evaluate_static_outside_the_box_is_refused_and_never_a_percentage(capsys, tmp_path, hop):
    """Was: `evaluate --static` labelled the flipped flight "+8153.9 %"."""
    g = _gains_file(tmp_path / "wild.toml", kP1_att=1e300)
    rc, _, err = run_cli(capsys, ["evaluate", "--static", str(g), "--trajectory", hop])
    assert rc == 2 and "outside the gain law's box" in _error_line(err)
    rc, stdout, err = run_cli(capsys, ["evaluate", "--static", str(g), "--trajectory", hop, "--seeds", "2", "--force"])
    assert rc == EXIT_DIVERGED, err
    static_row = next(line for line in stdout.splitlines() if "static optimum" in line)
    assert "%" not in static_row and "diverged on 2 of 2 flights" in static_row, static_row
    rc, stdout, _ = run_cli(capsys, ["evaluate", "--static", str(g), "--trajectory", hop, "--force", "--json"])
    data = json.loads(stdout)
    assert rc == EXIT_DIVERGED and data["static_rmse"] is None and data["static_change_pct"] is None
    assert data["per_seed_rmse"]["static"] == [None] and data["manual_rmse"] > 0
    assert data["diverged"]["static"][0]["seed"] == 0 and "tilt" in data["diverged"]["static"][0]["reason"]
    assert data["diverged"]["manual"] == [] and data["diverged"]["tuned"] == []


@pytest.mark.parametrize(("what", "file", "needle"), [
    ("--params", "[vehicle]\nm = 100.0\nTmax = 400.0\n", "mass ratio 83.33"),
    ("--params", "[controller]\nrate_hz = 20000.0\n", "controller.rate_hz 2e+04 Hz"),
    ("--params", "[gains]\nkP2_z = 500.0\n", "kP2_z = 500, ratio 25.25"),
    ("--plant-params", "[vehicle]\nm = 3.6\nTmax = 30.0\n", "simulated mass ratio 3"),
    ("--plant-params", "[plant]\nmotor_tau_s = 2.0\n", "plant.motor_tau_s 2 s"),
    ("--scenario", "motor_tau_s = 1.5\n", "motor_tau_s 1.5 s"),
    ("--scenario", "drag = true\ngust = true\n[[gusts]]\namplitude_mps = 80.0\nstart_s = 1.0\nduration_s = 1.0\n",
     "gusts[0].amplitude_mps 80 m/s"),
    ("--scenario", "drag = true\nturbulence = true\nw20 = 30.0\nrandomize = 0.5\n", "w20 45 m/s"),
    ("--scenario", "external_force = true\nexternal_force_ned = [1000.0, 0.0, 0.0]\n", "external force 84.95"),
])
def test_simulate_refuses_each_kind_of_absurd_input(capsys, tmp_path, hop, what, file, needle):
    path = tmp_path / "input.toml"
    path.write_text(file)
    out = tmp_path / "never"
    rc, _, err = run_cli(capsys, ["simulate", what, str(path), "--trajectory", hop, "--out", str(out)])
    line = _error_line(err)
    assert rc == 2 and needle in line and "input.toml" in line, line
    assert not out.exists()


def test_linearize_refuses_a_motor_lag_beyond_the_envelope_unless_forced(capsys):
    rc, _, err = run_cli(capsys, ["linearize", "--motor-tau", "0.5", "--no-tau-search"])
    assert rc == 2 and "motor time constant 0.5 s" in _error_line(err)
    rc, _, err = run_cli(capsys, ["linearize", "--motor-tau", "0.5", "--no-tau-search", "--force", "--json"])
    assert rc == 0 and "flown anyway: --force" in err


# ------------------------------------------------------------- gains files set every gain


@pytest.mark.parametrize("argv", [["simulate", "--gains"], ["evaluate", "--static"], ["linearize", "--gains"]])
def test_a_gains_file_missing_a_gain_is_refused(capsys, tmp_path, argv):
    """Was: the missing gains silently came from the defaults."""
    path = tmp_path / "one.toml"
    path.write_text("[gains]\nkP1_att = 5.0\n")
    rc, _, err = run_cli(capsys, [*argv, str(path)])
    line = _error_line(err)
    assert rc == 2 and "sets 1 of the 10 gains of the paper's controller" in line, line
    assert "missing kP1_z, kP2_z, kP1_xy, kP2_xy, kD_xy, kP1_psi, kP2_att, kP2_psi, kD_att" in line


def test_a_controller_with_integral_gains_needs_them_in_its_gains_file(tmp_path):
    from quadgen.model.params import ParamsError, load_controller
    from quadgen.sim.conditions.gains_file import controller_gains, load_gains

    cascade = load_controller("cascade")
    assert controller_gains(cascade) == layout.GAINS and len(controller_gains(load_params())) == 10
    g = _gains_file(tmp_path / "ten.toml")
    with pytest.raises(ParamsError, match="sets 10 of the 12 gains of the controller of .*cascade.toml; missing "
                                          "kI_z, kI_xy"):
        load_gains(g, cascade)


def test_evaluate_auto_static_skips_the_paper_optimum_for_another_controller(capsys, hop):
    """The shipped static gains are the optimum around the paper's manual gains: for the cascade controller
    (integral gains, another box) they would now be refused, so `--static auto` leaves them out, with a note."""
    cascade = ROOT / "quadgen" / "data" / "controllers" / "cascade.toml"
    rc, stdout, err = run_cli(capsys, ["evaluate", "--params", str(cascade), "--trajectory", hop])
    assert rc == 0 and "no static comparison" in err and "static optimum" not in stdout, err


# ------------------------------------------------------------------------------- seeds


def test_evaluate_seeds_are_bounded(capsys, tmp_path):
    """Was: `evaluate --seeds 100000000000` ended in a MemoryError traceback."""
    rc, _, err = run_cli(capsys, ["evaluate", "--seeds", "100000000000"])
    line = _error_line(err)
    assert rc == 2 and "--seeds" in line and "at most 1000" in line, line
    long = tmp_path / "long.csv"
    long.write_text("t,x,y,z,yaw\n0,0,0,0,0\n1000,0,0,-1,0\n")  # 20000 agent steps: at most 50 seeds
    rc, _, err = run_cli(capsys, ["evaluate", "--seeds", "60", "--trajectory", str(long)])
    assert rc == 2 and "at most 50 flights on this trajectory" in _error_line(err)


# ----------------------------------------------------------------------------- divergence


def test_divergence_names_the_first_sample_outside_and_why():
    from quadgen.sim.engine.divergence import divergences

    t = np.arange(5) * 0.05
    x = np.zeros((5, 5, layout.N_STATE))
    ref = np.zeros((5, 5, layout.N_REF))
    err = np.zeros((5, 5))
    x[3:, 1, 6] = 2.0                 # vehicle 1 rolled 115 deg from t = 0.15 s
    x[2:, 2, 0] = 150.0               # vehicle 2 150 m from the reference from t = 0.10 s
    x[4, 3, 3] = 120.0                # vehicle 3 at 120 m/s at t = 0.20 s
    x[1:, 4, 5] = np.nan              # vehicle 4 not finite from t = 0.05 s
    ref[:, 0, 0] = np.nan             # vehicle 0: a NaN reference axis (not controlled) is no divergence
    found = divergences(t, x, ref, err)
    assert found[0] is None
    assert found[1].t_s == pytest.approx(0.15) and found[1].reason == "tilt 115 deg > 90 deg"
    assert found[2].t_s == pytest.approx(0.10) and found[2].reason == "distance from the reference 150 m > 100 m"
    assert found[3].text() == "diverged at t = 0.20 s (speed 120 m/s > 100 m/s)"
    assert found[4].to_dict() == {"t_s": 0.05, "reason": "state not finite"}


def test_every_backend_reports_the_same_divergence(hop):
    from quadgen.sim.engine.runner import fly
    from quadgen.sim.learning.env import make_flight
    from quadgen.sim.reference.trajectories import get_trajectory

    params = load_params()
    gains = params.gains.to_vector()
    gains[layout.GAINS.index("kP1_att")] = 1e300
    found = {}
    for backend in ("c", "numpy"):
        flight = make_flight(params, "nominal", get_trajectory(hop, params.trajectory), 1, backend)
        found[backend] = fly(flight, [0], gains=gains).divergence[0]
    assert found["c"] is not None and found["c"] == found["numpy"]


def test_a_robustness_cell_with_a_diverged_flight_is_marked_and_exits_3(capsys, tmp_path, hop):
    g = _gains_file(tmp_path / "wild.toml", kP1_att=1e300)
    out = tmp_path / "rob"
    rc, stdout, err = run_cli(capsys, ["robustness", str(g), "--quick", "--conditions", "nominal", "--trajectories",
                                    hop, "--mismatches", "none", "--seeds", "1", "--force", "--out", str(out)])
    assert rc == EXIT_DIVERGED, err
    assert "DIVERGED (manual/static/agent flights: 0/0/1)" in stdout, stdout
    cell = json.loads((out / "robustness.json").read_text())["cells"][0]
    assert cell["diverged"] == {"manual": 0, "static": 0, "agent": 1}
    assert cell["agent_rmse"] is None and cell["manual_rmse"] > 0


# ------------------------------------------------------------------------------ the gym env


def test_the_environments_refuse_a_nan_action(hop):
    from quadgen.sim.learning.env import GainTuningEnv, GainTuningVecEnv
    from quadgen.sim.reference.trajectories import get_trajectory

    traj = get_trajectory(hop, load_params().trajectory)
    env = GainTuningEnv(trajectory=traj)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action not finite \(vehicle 0 kP2_att = nan\)"):
        env.step(np.array([0.0, 0.0, np.nan, 0.0, 0.0], dtype=np.float32))
    env.step(np.array([2.0, 0.0, 0.0, 0.0, -3.0]))  # finite and outside the box: clipped, as before
    venv = GainTuningVecEnv(num_envs=2, trajectory=traj)
    venv.reset(seed=0)
    actions = np.zeros((2, layout.N_TUNED))
    actions[1, 4] = np.inf
    with pytest.raises(ValueError, match="vehicle 1 kD_att = inf"):
        venv.step(actions)
