"""The PX4 SITL + SIH benchmark harness (`quadgen px4`, quadgen/px4/; bench/px4_sih.py runs it).

Pure tests (always): the SIH vehicle against quadgen's mixer (eq 5), the Offboard reference against
quadgen's trajectory, the build-log warning count, and the ULog analysis on real PX4 logs: the two
pyulog test logs in ../shared/ulog/ and a flight of this harness (tests/data/px4_sih_stock.ulg, stock
PX4 flying the mission in SIH, trimmed to the topics the analysis reads).

With ``PX4_DIR`` set to a px4-tree OUT folder: the tree, the module build (zero warnings) and one
mission flown by stock PX4.  Without it those tests are skipped and say why.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.spatial.transform import Rotation

from quadgen.px4 import ulog_metrics as um
from quadgen.px4.process import pxh_lines
from quadgen.px4.reference import OffboardWindow, ReferenceError, circuit_state
from quadgen.px4.tree import count_diagnostics
from quadgen.px4.vehicle import VehicleError, run_params, sih_vehicle, stock_allocation
from quadgen.sim.reference.trajectories import CsvTrajectory, get_trajectory, helix_trajectory

ROOT = Path(__file__).resolve().parents[1]


SHARED_ULOG = ROOT.parent / "shared" / "ulog"
SAMPLE = SHARED_ULOG / "sample_px4_events.ulg"
SAMPLE_VTOL = SHARED_ULOG / "sample_log_small.ulg"
OWN_LOG = ROOT / "tests" / "data" / "px4_sih_stock.ulg"
OWN_LOG_RUN = ROOT / "tests" / "data" / "px4_sih_stock_mission.json"
PX4_DIR = os.environ.get("PX4_DIR")
PX4_LOCK = os.environ.get("PX4_LOCK")          # a lock file shared by the users of the tree, if any
needs_px4 = pytest.mark.skipif(not PX4_DIR, reason="PX4_DIR is not set: these tests need a PX4 v1.14 tree (a "
                               "px4-tree OUT folder with a SITL build): PX4_DIR=<OUT> pytest tests/test_px4_sih.py")
needs_samples = pytest.mark.skipif(not SAMPLE.is_file(), reason=f"{SAMPLE} (the pyulog test logs) is not there")


# -- the SIH vehicle ---------------------------------------------------------------------------------
def test_sih_vehicle_reproduces_quadgen_mixer(params, model) -> None:
    """SIH's force/torque model (simulator_sih/sih.cpp) with our parameters equals eq (5) for T = Tmax u."""
    sih = sih_vehicle(params, 0.05)
    rng = np.random.default_rng(0)
    for u in rng.uniform(0, 1, (20, 4)):
        thrust = sih["SIH_T_MAX"] * u.sum()
        roll = sih["SIH_L_ROLL"] * sih["SIH_T_MAX"] * (-u[0] + u[1] + u[2] - u[3])
        pitch = sih["SIH_L_PITCH"] * sih["SIH_T_MAX"] * (u[0] - u[1] + u[2] - u[3])
        yaw = sih["SIH_Q_MAX"] * (u[0] + u[1] - u[2] - u[3])
        ref = np.array(model["allocation"](params.vehicle.Tmax * u)).ravel()
        np.testing.assert_allclose([thrust, roll, pitch, yaw], ref, rtol=1e-12, atol=1e-12)
    assert sih["SIH_MASS"] == params.vehicle.m and sih["SIH_IZZ"] == params.vehicle.Izz
    assert sih["SIH_KDV"] == 0 and sih["SIH_KDW"] == 0 and sih["SIH_T_TAU"] == 0.05


def test_stock_allocator_geometry_matches_mixer(params, model) -> None:
    """PX4's effectiveness (ActuatorEffectivenessRotors: m_i = ct p_i x axis - ct km axis, axis = -z)
    from the CA_ROTORi_* we set is eq (5) per unit command."""
    ca = stock_allocation(params)
    axis = np.array([0.0, 0.0, -1.0])
    for i in range(4):
        ct, km = ca[f"CA_ROTOR{i}_CT"], ca[f"CA_ROTOR{i}_KM"]
        p = np.array([ca[f"CA_ROTOR{i}_PX"], ca[f"CA_ROTOR{i}_PY"], 0.0])
        moment = ct * np.cross(p, axis) - ct * km * axis
        u = np.zeros(4)
        u[i] = params.vehicle.Tmax
        ref = np.array(model["allocation"](u)).ravel()
        np.testing.assert_allclose(moment, ref[1:], atol=1e-12)
    hover = ca["MPC_THR_HOVER"] * 4 * params.vehicle.Tmax
    assert hover == pytest.approx(params.vehicle.m * params.vehicle.g)


def test_run_params_and_refusals(params) -> None:
    p = run_params(params, 0.005, 2.0, actor_enabled=False)
    assert p["IMU_GYRO_RATEMAX"] == p["IMU_INTEG_RATE"] == params.controller.rate_hz
    assert p["QG_ACTOR_EN"] == 0 and p["COM_OBL_RC_ACT"] == 5 and p["MIS_TAKEOFF_ALT"] == 2.0
    assert "QG_ACTOR_EN" not in run_params(params, 0.005, 2.0)
    with pytest.raises(VehicleError, match="SIH_T_TAU"):
        sih_vehicle(params, 0.001)
    quad_pwm = dataclasses.replace(params, vehicle=dataclasses.replace(params.vehicle, quadratic_pwm=True))
    with pytest.raises(VehicleError, match="linear"):
        sih_vehicle(quad_pwm, 0.05)


# -- the Offboard reference ------------------------------------------------------------------------
@pytest.mark.parametrize("traj", [get_trajectory("paper"), helix_trajectory()], ids=["paper", "helix"])
def test_feedforward_is_the_trajectory_derivative(traj) -> None:
    """Velocity and acceleration feed-forward = central differences of quadgen's own reference."""
    t1, t2, t3, t4, t5 = traj.phase_times
    corners = np.array(traj.phase_times)
    t = np.linspace(0.2, t5 - 0.2, 400)
    t = t[np.min(np.abs(t[:, None] - corners[None, :]), axis=1) > 0.01]
    h = 1e-4
    pos, vel, acc = circuit_state(traj, t)
    np.testing.assert_allclose(pos, traj.reference(t)[:, :3], atol=1e-12)
    fd_v = (traj.reference(t + h)[:, :3] - traj.reference(t - h)[:, :3]) / (2 * h)
    np.testing.assert_allclose(vel, fd_v, atol=1e-6)
    fd_a = (circuit_state(traj, t + h)[1] - circuit_state(traj, t - h)[1]) / (2 * h)
    np.testing.assert_allclose(acc, fd_a, atol=1e-5)
    speed = np.linalg.norm(vel[(t > t2) & (t < t3), :2], axis=1)
    np.testing.assert_allclose(speed, traj.circle_speed, rtol=1e-12)


def test_offboard_window_starts_at_the_anchor_and_after_the_corner() -> None:
    traj = get_trajectory("paper")
    win = OffboardWindow.from_trajectory(traj)
    t1, t2, t3, t4, _ = traj.phase_times
    assert (win.t_start, win.t_end) == (t1, t4)
    anchor = (3.0, -1.0, -2.4)
    sp = win.setpoint(0.0, anchor)
    assert sp.position == pytest.approx(anchor) and sp.velocity == (0.0, 0.0, 0.0)
    corner = win.setpoint(t2 - t1, anchor)          # the value after the corner
    assert corner.velocity[0] == pytest.approx(traj.circle_speed)
    assert corner.acceleration[1] == pytest.approx(traj.circle_speed ** 2 / traj.radius_m)
    end = win.setpoint(win.duration + 5.0, anchor)  # held at the end: back at the start point
    assert end.position == pytest.approx(anchor, abs=1e-9)


def test_window_parts() -> None:
    traj = get_trajectory("paper")
    win = OffboardWindow.from_trajectory(traj)
    t1, t2, t3, _, _ = traj.phase_times
    parts = win.parts(settle_s=2.0)
    assert parts["window"] == (0.0, win.duration)
    assert parts["hover"] == (0.0, t2 - t1) and parts["lap"] == (t2 - t1, t3 - t1)
    assert parts["lap_settled"] == (t2 - t1 + 2.0, t3 - t1)


def test_setpoint_type_masks_match_mavlink() -> None:
    """The ignore bits of SET_POSITION_TARGET_LOCAL_NED for each feed-forward choice, from pymavlink's enum."""
    from pymavlink.dialects.v20 import common as m

    from quadgen.deploy.offboard import TYPE_MASKS

    vel = m.POSITION_TARGET_TYPEMASK_VX_IGNORE | m.POSITION_TARGET_TYPEMASK_VY_IGNORE | \
        m.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    acc = m.POSITION_TARGET_TYPEMASK_AX_IGNORE | m.POSITION_TARGET_TYPEMASK_AY_IGNORE | \
        m.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    rate = m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    assert {"full": rate, "velocity": rate | acc, "none": rate | acc | vel} == TYPE_MASKS


def test_offboard_window_refuses_a_general_trajectory() -> None:
    csv = CsvTrajectory(np.array([0.0, 1.0]), np.zeros((2, 4)))
    with pytest.raises(ReferenceError, match="hover-circle-hover"):
        OffboardWindow.from_trajectory(csv)


# -- build log and start-up lines ------------------------------------------------------------------
def test_count_diagnostics_attributes_to_module_edges() -> None:
    log = "\n".join([
        "[1/9] Building CXX object src/lib/foo/CMakeFiles/foo.dir/foo.cpp.o",
        "../../src/lib/foo/foo.cpp:3:1: warning: unused variable 'x' [-Wunused-variable]",
        "[2/9] Building CXX object external_modules/modules/quadgen_rl/CMakeFiles/modules__quadgen_rl.dir/Q.cpp.o",
        "\x1b[01m\x1b[K/x/px4_app/src/modules/quadgen_rl/QuadgenRl.cpp:10:5:\x1b[m\x1b[K \x1b[01;35m\x1b[Kwarning: "
        "\x1b[m\x1b[Kshadow [\x1b[01;35m\x1b[K-Wshadow\x1b[m\x1b[K]",
        "/x/generated/c/quadgen_controller.c:7:1: error: comparison [-Werror=float-equal]",
        "   10 |   int x;",
        "[3/9] Building C object external_modules/modules/quadgen_rl/CMakeFiles/modules__quadgen_rl.dir/a.c.o",
        "FAILED: external_modules/modules/quadgen_rl/CMakeFiles/modules__quadgen_rl.dir/a.c.o",
        "/x/a.c:1:1: error: expected ';' before '}' token",
        "[4/9] Linking CXX executable bin/px4",
    ])
    warnings, errors = count_diagnostics(log, "quadgen_rl")
    assert warnings == ["QuadgenRl.cpp:10:5: warning: shadow [-Wshadow]",
                        "quadgen_controller.c:7:1: error: comparison [-Werror=float-equal]"]
    assert any("expected ';'" in e for e in errors) and any(e.startswith("FAILED:") for e in errors)


def test_pxh_lines() -> None:
    text = "# comment\nmc_pos_control stop\n\n mc_att_control stop ; quadgen_rl start # trailing\n"
    assert pxh_lines(text) == ["mc_pos_control stop", "mc_att_control stop", "quadgen_rl start"]


# -- ULog analysis ---------------------------------------------------------------------------------
def test_tilt_against_scipy() -> None:
    q = Rotation.random(500, random_state=1).as_quat()[:, [3, 0, 1, 2]]
    ez = Rotation.from_quat(q[:, [1, 2, 3, 0]]).apply([0, 0, 1])
    np.testing.assert_allclose(um.tilt_deg(q), np.degrees(np.arccos(np.clip(ez[:, 2], -1, 1))), atol=1e-6)


def test_correlation_time_of_a_gauss_markov_process() -> None:
    dt, tau = 0.02, 3.0
    a = math.exp(-dt / tau)
    rng = np.random.default_rng(3)
    x = lfilter([math.sqrt(1 - a * a)], [1.0, -a], rng.standard_normal(500_000))   # x_k = a x_k-1 + ...
    t = np.arange(x.size) * dt
    assert um.correlation_time(t, x) == pytest.approx(tau, rel=0.15)
    assert um.correlation_time(t, rng.standard_normal(x.size)) == pytest.approx(dt)


def _independent_att_error(log, window_boot: tuple[float, float], period_s: float) -> np.ndarray:
    """||e_eta|| at the agent steps with scipy: slerp of the estimate, the reference held, yaw wrapped."""
    from scipy.spatial.transform import Slerp

    t0 = log.t0_us / 1e6
    att, sp = log.data("vehicle_attitude"), log.data("vehicle_attitude_setpoint")
    ta = np.where(att["timestamp_sample"] > 0, att["timestamp_sample"], att["timestamp"]) / 1e6 - t0
    ts = sp["timestamp"] / 1e6 - t0
    a, b = window_boot[0] - t0, window_boot[1] - t0
    t = a + np.arange(int(np.floor((b - a) / period_s + 1e-9)) + 1) * period_s
    q = np.stack([att[f"q[{i}]"] for i in range(4)], 1).astype(float)[:, [1, 2, 3, 0]]
    est = Slerp(ta, Rotation.from_quat(q))(t)
    qd = np.stack([sp[f"q_d[{i}]"] for i in range(4)], 1).astype(float)[:, [1, 2, 3, 0]]
    ref = Rotation.from_quat(qd[np.searchsorted(ts, t, side="right") - 1])
    d = ref.as_euler("ZYX")[:, ::-1] - est.as_euler("ZYX")[:, ::-1]
    d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return np.linalg.norm(d, axis=1)


@needs_samples
def test_sample_px4_log() -> None:
    """PX4 SITL multicopter (pyulog's test log): auto take-off, loiter, return, landed and disarmed."""
    log = um.load(SAMPLE)
    s = um.flight_summary(log)
    seq = [n["nav_state"] for n in s["nav_states"]]
    i = seq.index("AUTO_TAKEOFF")
    assert seq[i:i + 3] == ["AUTO_TAKEOFF", "AUTO_LOITER", "AUTO_RTL"]
    assert 0 < s["airborne_s"] <= s["armed_s"] <= log.duration_s
    assert s["landed_and_disarmed"] and not s["disarmed_in_air"] and not s["lost_control"]
    assert s["failsafes"] == []
    assert s["rate_hz"] == pytest.approx(10.0, rel=0.1)     # actuator_motors logged every 100 ms by default
    assert 0 <= s["saturated_share"] <= 1
    air = [n["t"] for n in s["nav_states"]][i:i + 3]
    win = (air[0] + 1.0, air[2])
    e = um.window_attitude_error(log, win, 0.05)
    ref = _independent_att_error(log, win, 0.05)
    assert e.size == ref.size > 50
    np.testing.assert_allclose(e, ref, atol=1e-4)


@needs_samples
def test_old_or_foreign_logs() -> None:
    """A VTOL hardware log of an older PX4 (no actuator_motors, no failsafe_flags) is read without a crash
    and says why it has no saturation figure; a file that is not a ULog is refused with LogError."""
    s = um.flight_summary(um.load(SAMPLE_VTOL))
    assert s["saturated_share"] is None and s["rate_hz"] is None and s["armed_s"] > 0
    assert "actuator_motors" in s["saturation"]["note"]
    with pytest.raises(um.LogError, match="not a ULog"):
        um.load(SHARED_ULOG / "README.md")


@pytest.mark.skipif(not OWN_LOG.is_file(), reason=f"{OWN_LOG.name} is not in tests/data")
def test_own_stock_flight_log(params) -> None:
    """The harness's mission as flown by stock PX4 in SIH: every phase is in the log, PX4's one failsafe is
    the Offboard link loss, the loop ran at the IMU rate (400 Hz), and the run's figures follow."""
    from quadgen.px4 import run

    log = um.load(OWN_LOG)
    rec = json.loads(OWN_LOG_RUN.read_text())
    s = um.flight_summary(log)
    seq = [n["nav_state"] for n in s["nav_states"]]
    i = seq.index("AUTO_TAKEOFF")
    assert seq[i:i + 7] == ["AUTO_TAKEOFF", "AUTO_LOITER", "OFFBOARD", "AUTO_LOITER", "OFFBOARD", "AUTO_LOITER",
                            "AUTO_LAND"]
    assert len(s["failsafes"]) == 1 and s["failsafes"][0]["cause"] == [run.EXPECTED_FAILSAFE_CAUSE]
    t_loss = rec["mission"]["phases"]["link_loss"]["t_loss"]
    loss_t = float(log.params()["COM_OF_LOSS_T"])                   # PX4's Offboard timeout in this flight
    assert loss_t <= s["failsafes"][0]["t"] - t_loss + 0.05 < loss_t + 0.5
    a, b = rec["full_rate_window"]                                   # kept unthinned by ulog_trim
    t = um.boot_s(log, log.times("actuator_motors"))
    t = t[(t >= a) & (t <= b)]
    assert 1.0 / np.median(np.diff(t)) == pytest.approx(params.controller.rate_hz, rel=0.02)
    assert s["landed_and_disarmed"] and not s["disarmed_in_air"] and not s["lost_control"]
    win = OffboardWindow.from_trajectory(get_trajectory("paper"))
    out = run.analyse(log, rec["mission"], win, params.agent.period_s)
    assert out["takeoff"] and out["offboard"]["completed"]
    c0 = rec["mission"]["phases"]["offboard"]["t_start"]
    ref = _independent_att_error(log, (c0, c0 + win.duration), params.agent.period_s)
    assert out["offboard"]["agent_steps"] == ref.size == int(win.duration / params.agent.period_s) + 1
    assert out["att_err_rmse_rad"] == pytest.approx(math.sqrt(np.mean(ref ** 2)), rel=1e-3)
    assert out["max_position_error_m"] >= out["offboard"]["position_rms_m"] > 0
    parts = out["offboard"]["att_err_rmse_parts_rad"]
    assert parts["window"] == out["att_err_rmse_rad"] and parts["lap_settled"] < parts["lap"]
    est = s["estimate_errors"]                  # SIH's EKF2 against SIH's ground truth
    assert all(0 < v < 1.0 for v in est["pos_m"] + est["vel_mps"] + est["att_rad"] + est["rate_rps"])
    assert min(est["pos_corr_s"]) > 0.5         # a drifting estimate, not white noise


def test_run_checks() -> None:
    """A run passes only with every phase flown, a steady >= 50 Hz stream and exactly one failsafe, the
    link-loss one, inside the link-loss phase."""
    from quadgen.px4 import run

    fs = {"t": 62.2, "nav_state": "AUTO_LOITER", "cause": [run.EXPECTED_FAILSAFE_CAUSE], "messages": []}
    rec = {"result": "flown", "takeoff": True, "failsafes": [fs], "disarmed_in_air": False, "lost_control": False,
           "landed_and_disarmed": True,
           "mission": {"phases": {"offboard": {"ok": True, "stream_hz": 61.0, "stream_max_gap_s": 0.03},
                                  "hold": {"ok": True}, "land": {"ok": True},
                                  "link_loss": {"ok": True, "t_loss": 61.2, "t_end": 75.0}}}}
    assert all(run.checks(rec).values())
    blip = dict(fs, t=35.6)                          # a stalled stream during the circle
    assert not run.checks({**rec, "failsafes": [blip, fs]})["no_other_failsafe"]
    gap = json.loads(json.dumps(rec))
    gap["mission"]["phases"]["offboard"]["stream_max_gap_s"] = 1.1
    assert not run.checks(gap)["stream_ge_50hz"]
    assert not run.checks({**rec, "failsafes": []})["link_loss_failsafe"]
    assert run.checks({"result": "harness_error"}) == {"flown": False}


# -- the command line ------------------------------------------------------------------------------
def test_cli_bad_input_is_one_line(tmp_path: Path) -> None:
    """`quadgen px4` (and the bench script that runs it): a missing or wrong tree, a bad option: one
    line, exit 2; --help without any tree."""
    env = {k: v for k, v in os.environ.items() if k != "PX4_DIR"}
    cmd = [sys.executable, "-m", "quadgen.cli", "px4"]
    for args, msg in ((["--px4", str(tmp_path)], "not a px4-tree OUT folder"),
                      ([], "no PX4 tree"),
                      (["--px4", str(tmp_path), "--lag", "0.001"], "time constant"),
                      (["--px4", str(tmp_path), "--gains", "none"], "nothing to fly"),
                      (["--px4", str(tmp_path), "--mission", "square", "--step-hold", "2"], "--step-hold")):
        r = subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        assert msg in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "px4_sih.py"), "--px4", str(tmp_path)],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2 and "not a px4-tree OUT folder" in r.stderr
    r = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert r.returncode == 0 and "--controller" in r.stdout and "--mission" in r.stdout


# -- the square of position steps --------------------------------------------------------------------
def test_square_window_steps_and_parts() -> None:
    from quadgen.px4.reference import StepWindow

    w = StepWindow.square(6.0, hold_s=6.0)
    anchor = (1.0, 2.0, -3.0)
    assert w.duration == w.lead_s + 24.0 and w.switch_times() == [2.0, 8.0, 14.0, 20.0]
    p, v, a, yaw = w.setpoints(np.array([0.0, 1.99, 2.0, 8.5, 14.0, 25.9, 99.0]), anchor)
    np.testing.assert_allclose(p - anchor, [[0, 0, 0], [0, 0, 0], [6, 0, 0], [6, 6, 0], [0, 6, 0], [0, 0, 0],
                                            [0, 0, 0]])
    assert not v.any() and not a.any() and not yaw.any()          # position only: a step has no derivative
    parts = w.parts()
    assert parts["step2"] == (8.0, 14.0) and parts["step2_settled"] == (11.0, 14.0)
    sp = w.setpoint(3.0, anchor)
    assert sp.position == (7.0, 2.0, -3.0) and sp.velocity == (0.0, 0.0, 0.0)


def test_time_within_a_radius() -> None:
    t = np.arange(0.0, 6.0, 0.1)
    e = np.maximum(6.0 - 4.0 * t, 0.1)          # arrives at 1.425 s
    e[30] = 0.5                                   # a blip out at 3.0 s
    assert um.time_within(t, e, 0.0, 0.3) == pytest.approx(3.1)
    assert um.time_within(t, e, 0.0, 0.3, first=True) == pytest.approx(1.5)
    assert um.time_within(t, np.full(t.size, 1.0), 0.0, 0.3) is None
    assert um.time_within(t, np.full(t.size, 1.0), 0.0, 0.3, first=True) is None
    assert um.time_within(t, np.zeros(t.size), 0.0, 0.3) == 0.0


# -- with a PX4 tree -------------------------------------------------------------------------------
@needs_px4
def test_px4_tree_version() -> None:
    from quadgen.px4.tree import Px4Tree

    tree = Px4Tree(PX4_DIR)
    assert tree.version(tree.stock_build).startswith("v1.14")


@needs_px4
def test_module_builds_into_sitl_without_warnings(tmp_path: Path) -> None:
    """px4_app builds into its own SITL build folder with PX4's flags, zero warnings, and links."""
    from quadgen.px4.lock import exclusive
    from quadgen.px4.tree import Px4Tree

    tree = Px4Tree(PX4_DIR)
    with exclusive(Path(PX4_LOCK) if PX4_LOCK else None):
        b = tree.build(tree.src / "build" / "sitl_qg", ROOT / "px4_app", say=lambda s: None)
    assert b.ok, b.errors[:10]
    assert b.warnings == []
    assert (b.build_dir / "bin" / "px4-quadgen_rl").exists()


@needs_px4
def test_stock_px4_flies_the_mission(tmp_path: Path) -> None:
    """One stock run of the benchmark end to end (about 3 minutes of PX4 time)."""
    out = tmp_path / "px4_sih.json"
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "px4_sih.py"), "--px4", PX4_DIR, "--gains", "none",
                        "--stock", "--lag", "0.005", "--no-sitl", "--out", str(out), "--keep", str(tmp_path),
                        *(["--lock", PX4_LOCK] if PX4_LOCK else [])],
                       capture_output=True, text=True, timeout=900)
    res = json.loads(out.read_text())
    run = res["runs"][0]
    assert run["checks"] and all(run["checks"].values()), (run["checks"], r.stdout[-2000:])
    assert r.returncode == 0


def test_sitl_side_flies_the_baked_agent_on_its_own_observation() -> None:
    """The comparison's `quadgen sitl` flight builds the autopilot for the baked actor's observation kind:
    given the paper state, the robust (tracking-observation) agent left its envelope and the guard held
    the manual gains for 90 % of the flight, so its figure equalled the manual one to the last digit."""
    from quadgen.deploy.export import checkpoint_actor
    from quadgen.model import load_params
    from quadgen.px4.sitl_compare import baked_actor_source, sitl_run

    params = load_params()
    window = OffboardWindow.from_trajectory(get_trajectory("paper", params.trajectory))
    kind = checkpoint_actor(baked_actor_source()).observation
    agent = sitl_run(params, "agent", 0.005, window, feedforward=True)
    manual = sitl_run(params, "manual", 0.005, window, feedforward=True)
    assert agent["observation"] == kind and manual["observation"] == "paper"
    controller_steps = agent["status_counts"]["agent_step"] * params.steps_per_agent
    assert agent["status_counts"].get("guard", 0) < 0.5 * controller_steps
    assert agent["att_err_rmse_rad"] != manual["att_err_rmse_rad"]


def test_cells_group_runs_and_take_medians(tmp_path: Path) -> None:
    """The record's cells: runs grouped by controller and lag, medians over runs, a run that never
    stays within 0.3 m counting as never in the median time; the ratio figure is written."""
    from quadgen.px4.cells import cells
    from quadgen.px4.figure import ratio_figure

    def run(gains: str, lag: float, pos: float, t03: float | None, lost: bool = False) -> dict:
        return {"gains": gains, "motor_lag_s": lag, "lost_control": lost, "landed_and_disarmed": not lost,
                "passed": not lost, "att_err_rmse_rad": 0.02, "max_tilt_deg": 30.0, "saturated_share": 0.0,
                "steps": {"steps": [{}], "median_settled_rmse_m": pos, "median_settled_rmse_truth_m": pos + 0.1,
                          "median_time_to_0p3m_s": t03}}
    res = {"runs": [run("stock", 0.05, 0.4, None), run("stock", 0.05, 0.5, 2.0), run("stock", 0.05, 0.3, None),
                    run("cascade", 0.05, 0.2, 1.8), run("cascade", 0.05, 0.1, 1.6, lost=True),
                    run("cascade", 0.05, 0.15, 2.2), {"gains": "agent", "motor_lag_s": 0.05, "skipped": "no build"}]}
    got = {c["controller"]: c for c in cells(res, "square")}
    assert set(got) == {"stock", "quadgen_static"}
    s, q = got["stock"], got["quadgen_static"]
    assert s["runs"] == 3 and s["position_rmse_m"] == 0.4 and s["time_to_0p3m_s"] is None
    assert s["position_rmse_m_spread"] == [0.3, 0.5]
    assert q["position_rmse_m"] == 0.15 and q["time_to_0p3m_s"] == 1.8 and q["lost_control_runs"] == 1
    assert q["landed_and_disarmed_runs"] == 2 and q["vehicle"] == {"SIH_T_TAU": 0.05} and q["mission"] == "square"
    png = ratio_figure(list(got.values()), tmp_path / "ratio.png")
    assert png.stat().st_size > 1000


def test_figure_eight_is_smooth_and_closes() -> None:
    """The figure-eight window: two laps, back at the start, velocity and acceleration feed-forward
    equal to the curve's derivatives and continuous (no jump at the ramps)."""
    from quadgen.px4.reference import FigureEightWindow

    w = FigureEightWindow()
    s = np.linspace(0.0, w.duration, 40001)
    p, v, a, _ = w.setpoints(s, (1.0, 2.0, -3.0))
    np.testing.assert_allclose(p[0], (1.0, 2.0, -3.0), atol=1e-12)
    np.testing.assert_allclose(p[-1], (1.0, 2.0, -3.0), atol=1e-9)
    assert w._phase(np.array([w.duration]))[0] == pytest.approx(2 * np.pi * w.laps)
    ds = s[1] - s[0]
    np.testing.assert_allclose(np.gradient(p, ds, axis=0)[1:-1], v[1:-1], atol=2e-3)
    assert np.abs(np.diff(v, axis=0)).max() / ds < 1.1 * np.abs(a).max()     # no velocity jump
    assert np.abs(v).max() > 2.0 and np.abs(a).max() < 5.0


def test_sih_overrides_are_checked() -> None:
    """--sih NAME=VALUE: the flown vehicle's SIH parameters the controllers are not told."""
    from quadgen.model.params import load_params
    from quadgen.px4.benchmark import UsageError, parse_sih_overrides

    known = sih_vehicle(load_params(), 0.05)
    assert parse_sih_overrides(["SIH_MASS=1.56", "sih_kdv=0.2", "SIH_IXY=-0.001"], known) == {
        "SIH_MASS": 1.56, "SIH_KDV": 0.2, "SIH_IXY": -0.001}
    for bad, msg in (("SIH_MASS", "NAME=VALUE"), ("SIH_FOO=1", "NAME=VALUE"), ("SIH_T_TAU=0.1", "--lag"),
                     ("SIH_MASS=x", "not a number"), ("SIH_MASS=0", "positive"), ("SIH_KDV=-1", "not negative"),
                     ("SIH_IXX=nan", "positive")):
        with pytest.raises(UsageError, match=msg):
            parse_sih_overrides([bad], known)


def test_write_params_gives_a_qgc_file_of_the_controller(tmp_path: Path) -> None:
    """`quadgen px4 --write-params FILE [--controller NAME]`: no PX4 needed; every QG_* value of that
    controller, in QGroundControl's format; an unwritable path is one line, exit 2."""
    from quadgen.deploy.px4_params import px4_values
    from quadgen.model.params import load_controller
    from quadgen.px4.px4_cli import px4_main

    for name in ("cascade", "paper"):
        out = tmp_path / f"{name}.params"
        args = ["--write-params", str(out)] + (["--controller", "stock", name] if name == "paper" else [])
        assert px4_main(args) == 0
        rows = [ln.split("\t") for ln in out.read_text().splitlines() if not ln.startswith("#")]
        got = {r[2]: float(r[3]) for r in rows}
        assert all(r[:2] == ["1", "1"] and r[4] == "9" for r in rows)
        assert got == pytest.approx(px4_values(load_controller(name)), rel=1e-8)
    assert px4_main(["--write-params", str(tmp_path / "no" / "x.params")]) == 2


def test_write_params_tells_the_module_another_vehicle(tmp_path: Path) -> None:
    """`--write-params FILE --params VEHICLE`: the deployed controller's gains, told that vehicle through
    QG_MASS ... QG_CD_CL (no new firmware for another vehicle); every vehicle constant the module takes
    maps to the model's parameter of that name."""
    from quadgen.deploy.px4_params import CONTROLLER_PARAMS
    from quadgen.model import layout
    from quadgen.model.params import DEPLOYED, load_controller
    from quadgen.px4.px4_cli import px4_main

    veh = tmp_path / "heavy.toml"
    veh.write_text("[vehicle]\nm = 2.5\nIxx = 0.04\nIyy = 0.05\nIzz = 0.08\nTmax = 15.0\n")
    out = tmp_path / "heavy.params"
    assert px4_main(["--write-params", str(out), "--params", str(veh)]) == 0
    got = {r.split("\t")[2]: float(r.split("\t")[3]) for r in out.read_text().splitlines() if not r.startswith("#")}
    told = tuple(got[k] for k in ("QG_MASS", "QG_IXX", "QG_IYY", "QG_IZZ", "QG_TMAX"))
    assert told == (2.5, 0.04, 0.05, 0.08, 15.0)
    cascade = load_controller(DEPLOYED)
    assert got["QG_KP1_XY"] == pytest.approx(cascade.gains.kP1_xy) and got["QG_ARM"] == pytest.approx(cascade.vehicle.l)
    assert {"m", "l", "Ixx", "Iyy", "Izz", "Tmax", "cD_cL"} <= set(CONTROLLER_PARAMS.values()) <= set(layout.PARAMS)
