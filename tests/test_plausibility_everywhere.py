"""The plausible envelope (docs/plausibility.md) where the last inputs enter: ``sitl``, ``train``,
``optimize-gains``, ``robustness`` and ``replay`` refuse a scenario, parameter file or gains file beyond
it in one line (exit 2) unless forced, ``robustness --seeds`` and ``optimize-gains --seeds`` are bounded,
and ``vehicle fit`` refuses a damaged ULog as ``identify`` does (``--force`` fits what could be read).

Each test was written before its fix and failed then: the command flew (or began to fly) the input.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from quadgen.model.params import load_params
from tests.helpers import run_cli
from tests.test_plausibility import _gains_file

ROOT = Path(__file__).resolve().parents[1]
MANUAL = load_params().gains
STOCK_LOG = ROOT / "tests" / "data" / "px4_sih_stock.ulg"
FORCED = "flown anyway: --force"



def _refused(rc: int, err: str, command: str) -> str:
    """The one refusal line of ``quadgen COMMAND`` (exit 2, no traceback)."""
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, (rc, err)
    assert lines[0].startswith(f"quadgen {command}: error: "), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def storm(tmp_path_factory) -> str:
    """A mean wind of 1e6 m/s: absurd."""
    path = tmp_path_factory.mktemp("scen") / "storm.toml"
    path.write_text("drag = true\nmean_wind = true\nmean_wind_ned = [0.0, 1e6, 0.0]\n")
    return str(path)


@pytest.fixture(scope="module")
def gale(tmp_path_factory) -> str:
    """A mean wind of 30 m/s: beyond the envelope (23 m/s) but a flight that ends, for the forced runs."""
    path = tmp_path_factory.mktemp("scen") / "gale.toml"
    path.write_text("drag = true\nmean_wind = true\nmean_wind_ned = [0.0, 30.0, 0.0]\n")
    return str(path)


@pytest.fixture(scope="module")
def hop(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("traj") / "hop.csv"
    path.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-1,0\n4,1.5,0.5,-1.2,0.4\n6,1.5,0.5,-1.2,0.4\n")
    return str(path)


# ------------------------------------------------------------------------------------------------ sitl


def test_sitl_refuses_a_wind_of_1e6_and_flies_it_with_force(capsys, storm, gale, hop):
    rc, out, err = run_cli(capsys, ["sitl", "--manual", "--scenario", storm, "--trajectory", hop])
    line = _refused(rc, err, "sitl")
    assert "mean wind 1e+06 m/s" in line and "--force" in line and out == "", line
    rc, out, err = run_cli(capsys, ["sitl", "--manual", "--scenario", gale, "--trajectory", hop, "--force"])
    assert rc == 0 and FORCED in err and "RMSE" in out, (rc, err)


def test_sitl_refuses_a_parameter_file_beyond_the_envelope(capsys, tmp_path):
    """The nominal vehicle (1.2 kg) /40 in mass: outside x0.1 .. x10."""
    text = (ROOT / "quadgen" / "data" / "default_params.toml").read_text()
    path = tmp_path / "light.toml"
    path.write_text(text.replace("\nm = 1.2 ", "\nm = 0.03 ", 1))
    rc, _, err = run_cli(capsys, ["sitl", "--manual", "--params", str(path)])
    assert "mass ratio 0.025" in _refused(rc, err, "sitl")


# ----------------------------------------------------------------------------------------------- train


def test_train_refuses_a_wind_of_1e6_and_gains_beyond_the_envelope(capsys, tmp_path, storm):
    rc, _, err = run_cli(capsys, ["train", "--scenario", storm, "--out", str(tmp_path / "a"), "--no-progress"])
    assert "mean wind 1e+06 m/s" in _refused(rc, err, "train")
    g = _gains_file(tmp_path / "wild.toml", kP1_z=MANUAL.kP1_z * 1000)
    rc, _, err = run_cli(capsys, ["train", "--init-gains", str(g), "--out", str(tmp_path / "b"), "--no-progress"])
    assert "wild.toml" in _refused(rc, err, "train")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_train_force_envelope_lifts_the_refusal_with_a_note(capsys, tmp_path, storm):
    """With --force-envelope the wind is noted and the command goes on (to the next input, a missing config)."""
    rc, _, err = run_cli(capsys, ["train", "--scenario", storm, "--force-envelope", "--config",
                               str(tmp_path / "missing.toml"), "--out", str(tmp_path / "a"), "--no-progress"])
    assert rc == 2 and FORCED in err and "mean wind" in err and "missing.toml" in err.splitlines()[-1], err


# ------------------------------------------------------------------------------------- optimize-gains


def test_optimize_gains_refuses_a_wind_of_1e6_unless_forced(capsys, tmp_path, storm):
    rc, _, err = run_cli(capsys, ["optimize-gains", "--scenario", storm, "--out", str(tmp_path / "g.toml")])
    assert "mean wind 1e+06 m/s" in _refused(rc, err, "optimize-gains")
    rc, _, err = run_cli(capsys, ["optimize-gains", "--scenario", storm, "--force", "--popsize", "1",
                               "--out", str(tmp_path / "g.toml")])
    assert rc == 2 and FORCED in err and "--popsize" in err.splitlines()[-1], err


@pytest.mark.parametrize("argv", [["--seeds", "100000000000"], ["--seeds", "1000", "--popsize", "10"]])
def test_optimize_gains_seeds_are_bounded(capsys, tmp_path, argv):
    rc, _, err = run_cli(capsys, ["optimize-gains", *argv, "--out", str(tmp_path / "g.toml")])
    assert "--seeds" in _refused(rc, err, "optimize-gains")


# ------------------------------------------------------------------------------------------ robustness


def test_robustness_seeds_are_bounded(capsys, tmp_path):
    rc, _, err = run_cli(capsys, ["robustness", "--seeds", "100000000000", "--out", str(tmp_path / "r")])
    assert "--seeds" in _refused(rc, err, "robustness")
    rc, _, err = run_cli(capsys, ["robustness", "--seeds", "1000", "--out", str(tmp_path / "r")])  # x 4 mismatches
    assert "--seeds" in _refused(rc, err, "robustness")
    assert not (tmp_path / "r").exists()


def test_robustness_refuses_a_condition_a_static_set_and_a_candidate_beyond_the_envelope(capsys, tmp_path, storm):
    out = str(tmp_path / "r")
    rc, _, err = run_cli(capsys, ["robustness", "--quick", "--conditions", f"nominal,{storm}", "--out", out])
    assert "mean wind 1e+06 m/s" in _refused(rc, err, "robustness")
    wild = _gains_file(tmp_path / "wild.toml", kP1_att=MANUAL.kP1_att * 100)
    rc, _, err = run_cli(capsys, ["robustness", "--quick", "--static", str(wild), "--out", out])
    assert "wild.toml" in _refused(rc, err, "robustness")
    rc, _, err = run_cli(capsys, ["robustness", str(wild), "--quick", "--out", out])
    assert "wild.toml" in _refused(rc, err, "robustness")
    assert not (tmp_path / "r").exists()


def test_robustness_flies_a_condition_beyond_the_envelope_with_force(capsys, tmp_path, gale, hop):
    manual = _gains_file(tmp_path / "manual.toml")
    rc, out, err = run_cli(capsys, ["robustness", str(manual), "--conditions", gale, "--trajectories", hop,
                                 "--mismatches", "none", "--seeds", "1", "--force", "--out", str(tmp_path / "r")])
    assert rc in (0, 3) and FORCED in err and (tmp_path / "r" / "robustness.json").is_file(), (rc, err)


# ---------------------------------------------------------------------------------------------- replay


def test_replay_refuses_a_wind_of_1e6_and_gains_beyond_the_envelope(capsys, tmp_path, storm):
    rc, _, err = run_cli(capsys, ["replay", str(STOCK_LOG), "--scenario", storm])
    assert "mean wind 1e+06 m/s" in _refused(rc, err, "replay")
    wild = _gains_file(tmp_path / "wild.toml", kD_xy=MANUAL.kD_xy * 100)
    rc, _, err = run_cli(capsys, ["replay", str(STOCK_LOG), "--gains", str(wild)])
    assert "wild.toml" in _refused(rc, err, "replay")


def test_replay_flies_a_gale_with_force(capsys, gale):
    rc, out, err = run_cli(capsys, ["replay", str(STOCK_LOG), "--scenario", gale, "--force", "--json"])
    assert rc == 0 and FORCED in err, (rc, err)


# --------------------------------------------------------------------------------------- vehicle fit


def _corrupted(tmp_path: Path) -> Path:
    """The stock log with 5,000 bytes inverted in one block of its data (as tests/test_logs_integrity.py)."""
    data = bytearray(STOCK_LOG.read_bytes())
    n = len(data)
    data[n // 2: n // 2 + 5000] = bytes(b ^ 0xFF for b in data[n // 2: n // 2 + 5000])
    path = tmp_path / "block.ulg"
    path.write_bytes(bytes(data))
    return path


def test_vehicle_fit_refuses_a_damaged_log_as_identify_does(capsys, tmp_path):
    path = _corrupted(tmp_path)
    argv = [str(path), "--mass", "1.0", "--out", str(tmp_path / "veh")]
    rc, out, err = run_cli(capsys, ["vehicle", "fit", *argv])
    line = _refused(rc, err, "vehicle")
    assert f"{path}: " in line and "corrupt" in line and "--force" in line and out == "", line
    assert not (tmp_path / "veh" / "vehicle.toml").exists()
    rc, _, err = run_cli(capsys, ["vehicle", "fit", *argv, "--force"])  # fitted on what could be read, or why not
    assert "give --force" not in err and "Traceback" not in err, err
