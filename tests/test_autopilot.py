"""The autopilot C (templates/c/quadgen_autopilot.*.j2): rendering, the agent-rate schedule, the
observation, the gain law, every fallback path, the target build under QEMU (instruction counts), and
`quadgen export`."""

from __future__ import annotations

import json
import math
import re
import subprocess
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from quadgen.codegen.paths import ROOT, repo_relative
from quadgen.deploy import actor_export as ax
from quadgen.deploy import autopilot_export as apx
from quadgen.deploy import export_cli, firmware_cli
from quadgen.deploy.firmware import toolchain
from quadgen.deploy.firmware.checks import shipped_observation
from quadgen.model import layout
from quadgen.model.observation import KINDS
from quadgen.rl import shipped

A = apx
HOVER = np.zeros(12)
REF0 = np.array([0.0, 0.0, -2.0, 0.0])
#: Target figures (docs/spec.md section 8 budget: the 400 Hz step well inside 1/400 s at 168 MHz).  The
#: desaturating mixer and the per-input validity rule cost about 4,000 instructions a step: 24 us
#: at 168 MHz, 1 % of the 2.5 ms period.
MAX_CONTROLLER_INSTR = 5000
MAX_AUTOPILOT_INSTR = 6000
MAX_AGENT_STEP_INSTR = 45_000


@pytest.fixture(scope="module")
def arrays() -> dict[str, np.ndarray]:
    return ax.random_actor_arrays(0)


@pytest.fixture(scope="module")
def rendered(params) -> dict[str, str]:
    return apx.render_autopilot_c(params)


@pytest.fixture(scope="module")
def library(arrays, params) -> Path:
    return apx.build_host_library(arrays, params)


@pytest.fixture()
def ap(library, params) -> apx.HostAutopilot:
    return apx.HostAutopilot(library, params)


@pytest.fixture(scope="module")
def host_actor(arrays, tmp_path_factory) -> ax.HostActor:
    d = tmp_path_factory.mktemp("actor")
    ax.write_actor_c(arrays, d / "c", "test")
    return ax.HostActor.build(d / "c", d / "build")


def _tmax(params) -> float:
    """Tmax as the float C holds it (8.43f is slightly above 8.43)."""
    return float(np.float32(params.vehicle.Tmax))


def _flight_meas(rng: np.random.Generator) -> np.ndarray:
    x = np.zeros(12)
    x[0:3] = rng.normal(0, 0.5, 3) + [0, 0, -2]
    x[3:6] = rng.normal(0, 0.2, 3)
    x[6:9] = rng.normal(0, 0.05, 3)
    x[9:12] = rng.normal(0, 0.1, 3)
    return x


# ------------------------------------------------------------------------------------ rendering


def test_render_deterministic_labelled_and_from_params(params, rendered):
    again = apx.render_autopilot_c(params)
    assert set(rendered) == {"quadgen_autopilot.h", "quadgen_autopilot.c"}
    for name, text in rendered.items():
        assert again[name].encode() == text.encode()
        first = text.splitlines()[0]
        assert f"templates/c/{name}.j2" in first and "do not edit" in first and "quadgen.codegen" in first
        for local in (str(ROOT), str(Path.home()), tempfile.gettempdir()):
            assert local not in text
    h = rendered["quadgen_autopilot.h"]
    assert "#define QUADGEN_STEPS_PER_AGENT 20\n" in h
    assert "#define QUADGEN_AUTOPILOT_GAIN_LAW_A 0.4f\n" in h
    # Rates come from the parameters: 200 Hz control and a 0.1 s agent period give 20 steps too,
    # 200 Hz with 0.05 s gives 10.
    p2 = replace(params, controller=replace(params.controller, rate_hz=200.0))
    assert "#define QUADGEN_STEPS_PER_AGENT 10\n" in apx.render_autopilot_c(p2)["quadgen_autopilot.h"]
    # The Python mirror of the status bits is the header's.
    bits = {m.group(1): 1 << int(m.group(2))
            for m in re.finditer(r"#define QUADGEN_AUTOPILOT_(\w+) \(\(uint32_t\)1u << (\d+)\)", h)}
    assert bits == {name: getattr(apx, f"STATUS_{name}") for name in bits} and len(bits) == 9
    c = rendered["quadgen_autopilot.c"]
    for name in layout.TUNED_GAINS:
        assert f"gains->{name} = s->k[" in c
    assert "malloc" not in c and "double" not in c


def test_strict_host_and_target_builds(arrays, params, tmp_path):
    paths = apx.stage_sources(tmp_path, arrays, params)
    src = paths["quadgen_autopilot.c"]
    strict = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion",
              "-Wconversion", "-Wshadow", "-Wstrict-prototypes", "-Wmissing-prototypes"]
    proc = subprocess.run(["gcc", *strict, "-c", str(src), "-o", str(tmp_path / "h.o")], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    # C++ consumers (the PX4 module) include the header.
    proc = subprocess.run(["g++", "-std=c++14", "-Wall", "-Wextra", "-Werror", "-fsyntax-only", "-x", "c++",
                           str(paths["quadgen_autopilot.h"])], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    missing = toolchain.missing_tools()
    if missing:
        pytest.fail(f"ARM toolchain missing ({', '.join(missing)}): run `make toolchain`")
    obj = tmp_path / "t.o"
    toolchain.run_tool([toolchain.CC, *toolchain.TARGET_CFLAGS, f"-I{tmp_path}", "-c", str(src), "-o", str(obj)])
    assert toolchain.double_symbols([obj]) == []
    stack, _ = toolchain.max_stack_frame([obj.with_suffix(".su")])
    assert stack <= 256


# ------------------------------------------------------------------------------------ behaviour


def test_agent_schedule_and_held_gains(ap, params):
    rng = np.random.default_rng(3)
    k_prev = None
    for step in range(3 * params.steps_per_agent + 1):
        status, out = ap.step(_flight_meas(rng), REF0)
        agent = bool(status & A.STATUS_AGENT_STEP)
        assert agent == (step % params.steps_per_agent == 0), step
        assert not status & A.STATUS_ACTOR_FALLBACK
        if not agent:
            np.testing.assert_array_equal(out["k"], k_prev)  # held between agent steps
        k_prev = out["k"]
        assert np.all(np.isfinite(out["T"])) and np.all((out["T"] >= 0) & (out["T"] <= _tmax(params)))


def test_observation_and_gain_law(ap, params, host_actor):
    """S = [p, eta, p_r - p, e_eta]; first e_eta = (0, 0, wrap(psi_r - psi)), later the previous
    controller step's; the tuned gains are k0 (1 + a n) with n the actor's output on S."""
    meas = _flight_meas(np.random.default_rng(1))
    meas[8] = 3.0
    ref = np.array([1.0, -0.5, -2.5, -3.0])
    obs = ap.observation(meas, ref)
    wrap = math.remainder(ref[3] - meas[8], 2 * math.pi)
    expect = np.concatenate([meas[0:3], meas[6:9], ref[0:3] - meas[0:3], [0.0, 0.0, wrap]])
    np.testing.assert_allclose(obs, expect.astype(np.float32), rtol=1e-6, atol=1e-6)
    status, out = ap.step(meas, ref)
    n_c, _ = host_actor.infer(obs.astype(np.float32)[None])
    np.testing.assert_allclose(out["n"], n_c[0], atol=1e-6)
    k0 = params.gains.tuned()
    np.testing.assert_allclose(out["k"], k0 * (1 + params.agent.gain_law_a * n_c[0]), rtol=1e-6)
    # The next observation carries this step's attitude error (from the controller's aux).
    obs2 = ap.observation(meas, ref)
    np.testing.assert_allclose(obs2[9:12], out["e_eta"], rtol=0, atol=0)
    assert abs(out["e_eta"][2] - wrap) < 1e-6


def test_actor_disabled_is_the_manual_controller(library, params):
    """Actor off: n = 0, the manual gains, the disabled + fallback flags; thrusts equal the double
    model's controller step to float precision."""
    from quadgen.sim.engine.backend import load_backend

    ap = apx.HostAutopilot(library, params, actor_enabled=False)
    backend = load_backend("c", params)
    rng = np.random.default_rng(7)
    ctrl = np.zeros((1, layout.N_CTRL))
    kp1 = params.gains.kP1_xy
    for i in range(45):
        meas = _flight_meas(rng)
        if i == 0:  # the autopilot's first step starts the outer filters at rest (absorb_reset)
            ctrl[0, 0], ctrl[0, 1] = -kp1 * meas[0] - meas[3], -kp1 * meas[1] - meas[4]
        status, out = ap.step(meas, REF0)
        assert status & A.STATUS_ACTOR_DISABLED and status & A.STATUS_ACTOR_FALLBACK
        np.testing.assert_array_equal(out["n"], 0.0)
        np.testing.assert_allclose(out["k"], params.gains.tuned(), rtol=1e-7)
        ctrl, thrust, aux = backend.controller_step(ctrl, meas[None], REF0[None], params.gains.to_vector()[None])
        np.testing.assert_allclose(out["T"], thrust[0], rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("where", ["meas", "ref", "yaw_ref"])
def test_non_finite_input_at_the_agent_step(ap, params, where):
    """A NaN/Inf position (measured or reference) reaches the observation: the actor falls back to
    the manual gains and says so.  A NaN yaw reference does not: the controller holds the measured
    yaw (e_psi = 0; PX4 semantics, not bad input) and the actor keeps tuning on a finite observation."""
    meas, ref = HOVER.copy(), REF0.copy()
    for _ in range(params.steps_per_agent - 1):
        ap.step(meas, ref)
    if where == "meas":
        meas[1] = np.nan
    elif where == "ref":
        ref[0] = np.inf
    else:
        ref[3] = np.nan
    # A NaN yaw reference is PX4's "hold yaw": not bad input (the measured yaw is held).
    flagged = 0 if where == "yaw_ref" else A.STATUS_BAD_INPUT
    status, out = ap.step(meas, ref)
    assert not status & A.STATUS_AGENT_STEP and status & A.STATUS_BAD_INPUT == flagged
    status, out = ap.step(meas, ref)
    assert status & A.STATUS_AGENT_STEP and status & A.STATUS_BAD_INPUT == flagged
    if where == "yaw_ref":
        assert not status & A.STATUS_ACTOR_FALLBACK and out["e_eta"][2] == 0.0
    else:
        assert status & A.STATUS_ACTOR_FALLBACK and status & A.STATUS_ACTOR_BAD_INPUT
        np.testing.assert_array_equal(out["n"], 0.0)
        np.testing.assert_allclose(out["k"], params.gains.tuned(), rtol=1e-7)
    assert np.all(np.isfinite(out["T"])) and np.all((out["T"] >= 0) & (out["T"] <= _tmax(params)))
    assert np.all((out["pwm"] >= 1000) & (out["pwm"] <= 2000))
    # Clean input again: the next agent step tunes again.
    for _ in range(params.steps_per_agent):
        status, out = ap.step(HOVER, REF0)
    assert status & A.STATUS_AGENT_STEP and not status & (A.STATUS_ACTOR_FALLBACK | A.STATUS_BAD_INPUT)


def test_tune_fallbacks(library, params):
    ap = apx.HostAutopilot(library, params, a=1.5)
    status, n, k = ap.tune(np.zeros(12))
    assert status & A.STATUS_GAIN_LAW_INVALID and status & A.STATUS_ACTOR_FALLBACK
    np.testing.assert_array_equal(n, 0.0)
    ap.configure(params)
    status, n, k = ap.tune(np.full(12, np.nan))
    assert status == A.STATUS_ACTOR_FALLBACK | A.STATUS_ACTOR_BAD_INPUT
    status, n, k = ap.tune(np.full(12, 3e38))
    assert status & A.STATUS_ACTOR_FALLBACK  # overflow inside the normalisation
    status, n, k = ap.tune(np.zeros(12))
    assert status == 0 and np.all(np.abs(n) <= 1)
    assert A.status_names(A.STATUS_ACTOR_FALLBACK | A.STATUS_SATURATED) == ["saturated", "actor_fallback"]


@pytest.mark.parametrize("phi, theta", [(0.0, math.pi / 2), (0.0, -math.pi / 2), (2.0, 0.0), (-2.5, 0.3),
                                        (math.pi, 0.0), (1.3, 1.3)])
def test_singular_and_inverted_attitudes(ap, params, phi, theta):
    meas = HOVER.copy()
    meas[6], meas[7] = phi, theta
    meas[9:12] = [0.3, -0.2, 0.1]
    for _ in range(params.steps_per_agent + 1):
        status, out = ap.step(meas, REF0)
        assert status & A.STATUS_ATTITUDE_LIMIT, A.status_names(status)
        assert np.all(np.isfinite(out["T"])) and np.all((out["T"] >= 0) & (out["T"] <= _tmax(params)))
        assert np.all((out["u"] >= 0) & (out["u"] <= 1))
    # Back to level: the flag clears.
    status, _ = ap.step(HOVER, REF0)
    assert not status & A.STATUS_ATTITUDE_LIMIT


def test_motor_commands_are_normalised_thrusts(ap, params):
    rng = np.random.default_rng(5)
    out, status = ap.run(np.array([_flight_meas(rng) for _ in range(40)]), REF0)
    f = apx.unpack_out(out)
    np.testing.assert_allclose(f["u"], f["T"] / params.vehicle.Tmax, atol=2e-6)


# ------------------------------------------------------------------------------------ target ISA


@pytest.fixture(scope="module")
def firmware(tmp_path_factory):
    missing = toolchain.missing_tools()
    if missing:
        pytest.fail(f"ARM toolchain/QEMU missing ({', '.join(missing)}): run `make toolchain`")
    build = tmp_path_factory.mktemp("firmware")
    rc = firmware_cli.firmware_check_main(["--build-dir", str(build), "--report", str(build / "report.json"),
                                           "--checks", ",".join(["controller_step", *_AUTOPILOT_CHECKS])])
    return rc, json.loads((build / "report.json").read_text())


def _autopilot_check_names() -> list[str]:
    """The autopilot checks of every observation kind: the shipped kind's unsuffixed, the others named."""
    shipped = shipped_observation()
    return [f"{step}{'' if kind == shipped else '_' + kind}" for kind in KINDS
            for step in ("autopilot_step", "autopilot_agent_step")]


_AUTOPILOT_CHECKS = _autopilot_check_names()


def test_controller_and_autopilot_on_cortex_m4f(firmware):
    rc, report = firmware
    c = report["checks"]
    print(f"\nCortex-M4F (QEMU): controller step {report['instr_controller_step']} instructions "
          f"(stack {c['controller_step']['max_stack_bytes']} B, dev vs host {c['controller_step']['max_dev']:.3g}, "
          f"vs float64 model {c['controller_step']['max_dev_float64']:.3g}); autopilot step "
          f"{report['instr_autopilot_step']}; agent step (actor + gain law + controller) "
          f"{report['instr_autopilot_agent_step']}; flash {c['autopilot_step']['flash_bytes']} B")
    assert rc == 0 and report["pass"], c
    assert len(_AUTOPILOT_CHECKS) == 2 * len(KINDS)
    assert {"autopilot_step", "autopilot_agent_step"} <= set(_AUTOPILOT_CHECKS)
    for name in ("controller_step", *_AUTOPILOT_CHECKS):  # each observation kind's autopilot on the target
        assert c[name]["passed"] and c[name]["status_match"] and c[name]["double_symbols"] == []
        assert c[name]["max_dev"] <= 1e-5
        if "agent_step" in name:
            assert c[name]["instructions_per_call"] <= MAX_AGENT_STEP_INSTR
    assert c["controller_step"]["max_dev_float64"] <= 1e-4
    assert report["instr_controller_step"] <= MAX_CONTROLLER_INSTR
    assert report["instr_autopilot_step"] <= MAX_AUTOPILOT_INSTR
    assert report["instr_autopilot_agent_step"] <= MAX_AGENT_STEP_INSTR


# ------------------------------------------------------------------------------------ quadgen export


def _checkpoint(path: Path, seed: int = 0) -> dict[str, np.ndarray]:
    from quadgen.rl.checkpoint import save_checkpoint
    from quadgen.rl.networks import Actor

    torch.manual_seed(seed)
    actor = Actor(np.zeros(12), np.ones(12))
    save_checkpoint(path, {"agent": {"actor": actor.state_dict()}, "config": {}, "obs_dim": 12, "act_dim": 5})
    return actor.export_arrays()


def test_export_writes_the_actor(tmp_path, capsys):
    arrays = _checkpoint(tmp_path / "agent.pt")
    out = tmp_path / "gen"
    assert export_cli.export_main([str(tmp_path / "agent.pt"), "--out", str(out)]) == 0
    expect = ax.render_actor_c(arrays, repo_relative(tmp_path / "agent.pt"))
    for name, text in expect.items():
        assert (out / name).read_text() == text
    assert "agent.pt" in (out / "quadgen_actor.c").read_text().splitlines()[0]
    assert str(tmp_path) not in (out / "quadgen_actor.c").read_text()
    assert not list(out.glob(".*.tmp"))
    assert "18821 parameters" in capsys.readouterr().out


def test_export_errors_are_clear(tmp_path, capsys, monkeypatch):
    out = tmp_path / "gen"
    assert export_cli.export_main([str(tmp_path / "missing.pt"), "--out", str(out)]) == 2
    assert "missing.pt" in capsys.readouterr().err and not out.exists()
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a torch file")
    assert export_cli.export_main([str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "corrupt.pt" in err and "quadgen export: error" in err
    monkeypatch.setattr(shipped, "DEFAULT_AGENT", tmp_path / "default_agent.pt")
    assert export_cli.export_main(["--out", str(out)]) == 2
    assert "no default agent" in capsys.readouterr().err
