"""`quadgen sitl` flies the PX4 module's reference: the trajectory as the trajectory_setpoint stream the
PX4 harness sends in Offboard (quadgen/deploy/sitl_setpoints.py), through the module's flight-mode unit
(generated/c/quadgen_modes.c, quadgen/deploy/sitl_modes.py) as QuadgenRl::reference() calls it.

- step by step, the reference SITL gives the autopilot is qg_modes_reference of the setpoint stream
  (replayed here through the test's own binding of the same C, tests/test_px4_modes.py), with a fresh
  setpoint every step, at the harness's 60 Hz, across a NaN-yaw segment and a gap in the stream;
- the NaN-yaw segment holds the heading where it began, the gap holds the point where the setpoint
  timed out (once, QG_SP_TIMEOUT after the last setpoint), as the module does;
- the fields each feed-forward choice leaves out are NaN, as PX4's MAVLink receiver makes them;
- the constants SITL's glue takes from the module are the module's.
"""

from __future__ import annotations

import ctypes as C
import json
import re
from pathlib import Path

import numpy as np
import pytest

from quadgen.deploy import actor_export as ax
from quadgen.deploy import sitl, sitl_cli, sitl_modes
from quadgen.deploy import sitl_setpoints as ssp
from quadgen.model import layout
from quadgen.px4.mission import MissionConfig
from quadgen.sim.reference.trajectories import CsvTrajectory
from tests.test_px4_modes import Inputs, Ref, Setpoint, State, build_modes_library

ROOT = Path(__file__).resolve().parents[1]
MODULE = ROOT / "px4_app" / "src" / "modules" / "quadgen_rl"
F32 = np.float32
#: REF columns of qg_modes_ref_t's fields.
REF_POS = [layout.REF.index(k) for k in ("x_r", "y_r", "z_r")]
REF_VEL = [layout.REF.index(k) for k in ("vx_r", "vy_r", "vz_r")]
REF_ACC = [layout.REF.index(k) for k in ("ax_r", "ay_r", "az_r")]
REF_YAW = layout.REF.index("psi_r")


@pytest.fixture(scope="module")
def modes_lib(tmp_path_factory: pytest.TempPathFactory) -> C.CDLL:
    return build_modes_library(tmp_path_factory.mktemp("sitl_modes") / "libqgmodes.so")


@pytest.fixture(scope="module")
def hop() -> CsvTrajectory:
    """12 s: up to 2 m in 2 s, 3 m north and a quarter turn by 8 s, hover."""
    t = np.array([0.0, 2.0, 8.0, 12.0])
    v = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, -2.0, 0.0], [3.0, 0.0, -2.0, 1.5], [3.0, 0.0, -2.0, 1.5]])
    return CsvTrajectory(t, v, "hop")


def _fly(params, traj, **kw) -> sitl.SitlResult:
    """The manual gains (the reference is the subject, not the actor) on the noisy sensors of seed 3."""
    return sitl.run_sitl(ax.random_actor_arrays(0), params, scenario="sensor_noise", trajectory=traj,
                         observation="paper", seed=3, actor_enabled=False, **kw)


def _replay(lib: C.CDLL, res: sitl.SitlResult, dt: float, timeout_s: float = 1.0) -> np.ndarray:
    """qg_modes_reference of the stream SITL flew, step by step, on the pose SITL measured: the module's
    glue (latest setpoint, fresh while younger than QG_SP_TIMEOUT; Offboard, armed, flown)."""
    stream, poses = res.setpoints, res.pose
    s = State()
    lib.qg_modes_init(C.byref(s))
    out = np.zeros((poses.shape[0], layout.N_REF))
    for k, pose in enumerate(poses):
        now = int(round(k * dt * 1e6))
        received = np.nonzero(stream.t_us <= now)[0]
        i = int(received[-1]) if received.size else -1
        row = stream.sp[i] if i >= 0 else np.full(ssp.N_SP, np.nan)
        sp = Setpoint(tuple(row[0:3]), tuple(row[3:6]), tuple(row[6:9]), row[9], row[10],
                      int(stream.t_us[i]) if i >= 0 else 0)
        fresh = i >= 0 and now < int(stream.t_us[i]) + int(timeout_s * 1e6)
        inp = Inputs(flown_mode=1, offboard=1, armed=1, nav_state=14, setpoint_fresh=int(fresh), now_us=now, dt=dt)
        ref = Ref()
        lib.qg_modes_reference(C.byref(s), C.byref(inp), C.byref(sp), C.byref((C.c_float * 3)(*pose[:3])),
                               float(pose[3]), C.byref(ref))
        out[k, REF_POS], out[k, REF_VEL] = list(ref.position), list(ref.velocity)
        out[k, REF_ACC], out[k, REF_YAW] = list(ref.acceleration), ref.yaw
    return out


def _stream_with_nan_yaw_and_gap(traj, n: int, dt: float) -> tuple[ssp.SetpointStream, tuple[float, float]]:
    base = ssp.offboard_stream(traj, n, dt, "velocity")   # the CSV's corners: no acceleration spike
    sp, t = base.sp.copy(), base.t_us * 1e-6
    sp[(t >= 3.0) & (t < 5.0), ssp.SLICES["yaw"]] = np.nan         # the mission leaves the yaw out for 2 s
    gap = (7.0, 9.5)                                                # and stops streaming for 2.5 s
    keep = (t < gap[0]) | (t >= gap[1])
    return ssp.SetpointStream(base.t_us[keep], sp[keep]), gap


def test_sitl_flies_qg_modes_reference_of_the_stream_with_a_nan_yaw_and_a_timeout(params, hop, modes_lib):
    dt = params.controller.dt
    n = int(round(hop.duration / params.agent.period_s)) * params.steps_per_agent
    stream, (g0, g1) = _stream_with_nan_yaw_and_gap(hop, n, dt)
    res = _fly(params, hop, setpoints=stream)
    ref, pose = res.reference, res.pose
    np.testing.assert_array_equal(ref, _replay(modes_lib, res, dt))           # the unit's output, step by step
    t = np.arange(n) * dt
    f32 = lambda a: np.asarray(a, dtype=F32).astype(float)  # noqa: E731  (what the unit's floats hold)
    # A fresh setpoint: flown as it is (floats), its velocity feed-forward included.
    flown = (t < 3.0) | ((t >= 5.0) & (t < g0))
    idx = stream.latest(ssp.step_times_us(n, dt))
    np.testing.assert_array_equal(ref[flown][:, REF_POS], f32(stream.sp[idx[flown], 0:3]))
    np.testing.assert_array_equal(ref[flown][:, REF_VEL], f32(stream.sp[idx[flown], 3:6]))
    np.testing.assert_array_equal(ref[flown][:, REF_YAW], f32(stream.sp[idx[flown], 9]))
    # NaN yaw: the heading measured when it began, held (no yawspeed setpoint).
    nan_yaw = (t >= 3.0) & (t < 5.0)
    first = int(np.argmax(nan_yaw))
    assert np.all(ref[nan_yaw, REF_YAW] == f32(pose[first, 3]))
    # The gap: the last setpoint flown while it is fresh (QG_SP_TIMEOUT, 1 s), then the hold point where it
    # timed out: the measured position, velocity 0 by position control (NaN), no acceleration, the heading.
    last = int(np.nonzero(stream.t_us * 1e-6 < g0)[0][-1])
    stale = (t >= g0) & (t < stream.t_us[last] * 1e-6 + 1.0)
    np.testing.assert_array_equal(ref[stale][:, REF_POS], np.broadcast_to(f32(stream.sp[last, 0:3]), (stale.sum(), 3)))
    hold = (t >= stream.t_us[last] * 1e-6 + 1.0) & (t < g1)
    k0 = int(np.argmax(hold))
    assert np.all(ref[hold][:, REF_POS] == f32(pose[k0, :3])) and np.all(ref[hold, REF_YAW] == f32(pose[k0, 3]))
    assert np.all(np.isnan(ref[hold][:, REF_VEL + REF_ACC]))
    assert res.mode_events["setpoint_timeout"] == 1 and res.mode_events["unflown_mode"] == 0
    back = t >= g1                                                  # the stream is back: flown again
    np.testing.assert_array_equal(ref[back][:, REF_POS], f32(stream.sp[idx[back], 0:3]))
    assert np.isfinite(res.rmse) and "bad_input" not in res.status_counts
    assert np.abs(pose[hold][:, :3] - f32(pose[k0, :3])).max() < 0.5     # it holds there


def test_at_the_harness_rate_the_latest_setpoint_is_flown(params, hop, modes_lib):
    """60 Hz (the harness's stream) against a 400 Hz controller: each setpoint is flown until the next."""
    hz = MissionConfig().stream_hz
    res = _fly(params, hop, stream_hz=hz, feedforward="velocity")
    dt = params.controller.dt
    assert res.setpoints.t_us.size == pytest.approx(hop.duration * hz, abs=2)
    np.testing.assert_array_equal(res.reference, _replay(modes_lib, res, dt))
    assert np.all(np.isnan(res.reference[:, REF_ACC])) and not np.any(np.isnan(res.reference[:, REF_VEL]))
    assert sum(res.mode_events.values()) == 0 and res.feedforward == "velocity"


def test_each_feedforward_choice_leaves_out_what_the_harness_mask_ignores(params):
    from quadgen.sim.reference.trajectories import get_trajectory

    paper = get_trajectory("paper", params.trajectory)
    t = np.arange(0.0, paper.duration, 0.05)
    full, vel, none = (ssp.setpoints(paper, t, ff) for ff in ("full", "velocity", "none"))
    assert np.isnan(full[:, 10]).all() and not np.isnan(full[:, :10]).any()   # never a yaw rate
    assert np.isnan(vel[:, 6:9]).all() and not np.isnan(vel[:, :6]).any()
    assert np.isnan(none[:, 3:9]).all() and not np.isnan(none[:, [0, 1, 2, 9]]).any()
    assert ssp.feedforward_name(True) == "full" and ssp.feedforward_name(False) == "none"
    with pytest.raises(ValueError, match="one of full, velocity, none"):
        ssp.feedforward_name("ful")
    # The paper's derivatives are the harness's (analytic): the circle's acceleration is R w^2, no corner spike.
    w = 2 * np.pi * paper.turns / paper.circle_s
    assert np.linalg.norm(full[:, 6:9], axis=1).max() == pytest.approx(paper.radius_m * w * w, rel=1e-9)


def test_paper_with_feedforward_flies_without_bad_input(params):
    """The paper's circle with feed-forward: the harness's analytic derivatives have no acceleration spike
    at the corners (the numerical ones had: 6 controller steps flagged bad input with the manual gains)."""
    res = sitl.run_sitl(ax.random_actor_arrays(0), params, observation="paper", actor_enabled=False,
                        feedforward=True)
    assert "bad_input" not in res.status_counts and res.feedforward == "full"


def test_glue_constants_are_the_module_s():
    header = (ROOT / "generated" / "c" / "quadgen_modes.h").read_text()
    defines = {int(v.rstrip("u")): k for k, v in re.findall(r"#define (QG_MODES_\w+) (\w+)", header)}
    assert {bit: name.removeprefix("QG_MODES_").lower() for bit, name in defines.items()} == sitl_modes.EVENTS
    yaml = (ROOT / "generated" / "px4" / "module.yaml").read_text()     # generated: make codegen
    block = yaml[yaml.index("QG_SP_TIMEOUT:"):]
    assert float(re.search(r"default: ([0-9.]+)", block).group(1)) == sitl_modes.SP_TIMEOUT_S
    cpp = (MODULE / "QuadgenRl.cpp").read_text()
    assert "math::max(_own.sp_timeout, 0.1f)" in cpp and sitl_modes.SP_TIMEOUT_FLOOR_S == 0.1
    assert "qg_modes_reference(&_modes, &in, &sp, pos, meas.psi, &r)" in cpp


def test_cli_feedforward_choice_and_stream_rate(capsys, tmp_path):
    csv = tmp_path / "hop.csv"
    csv.write_text("t,x,y,z,yaw\n0,0,0,0,0\n2,0,0,-2,0\n6,2,0,-2,0\n")
    assert sitl_cli.sitl_main(["--manual", "--trajectory", str(csv), "--feedforward", "velocity", "--stream-hz", "60",
                               "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["feedforward"] == "velocity" and report["mode_events"] == {} and np.isfinite(report["rmse"])
    assert sitl_cli.sitl_main(["--manual", "--trajectory", str(csv), "--stream-hz", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("quadgen sitl: error: setpoint rate 0")
