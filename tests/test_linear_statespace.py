"""A, B, C, D for python-control and MATLAB users: the documented StateSpace API, ``linearize --save``
(.npz, .mat) and the matrices in the JSON."""

from __future__ import annotations

import errno
import json

import control
import numpy as np
import pytest
from scipy.io import loadmat

from quadgen.analysis.linear_cli import linearize_main
from quadgen.analysis.linearize import DEFAULT_OUTPUTS, closed_loop_statespace, linearize
from quadgen.analysis.statespace_io import SaveError, check_output_path, save_state_space
from quadgen.analysis.trim import CL_STATE, MOTOR_STATE, trim_point
from quadgen.model import layout


def test_closed_loop_statespace_api(params):
    sys = closed_loop_statespace("hover", params)
    assert isinstance(sys, control.StateSpace) and sys.dt == params.controller.dt
    assert list(sys.state_labels) == list(CL_STATE)
    assert list(sys.input_labels) == list(layout.REF)
    assert list(sys.output_labels) == list(DEFAULT_OUTPUTS)
    lin = linearize(trim_point("hover", params), params)
    np.testing.assert_array_equal(sys.A, lin.A)
    np.testing.assert_array_equal(sys.B, lin.B)
    # the C matrix selects the named states; a unit x_r step settles at x = 1 (type-1 position loop)
    assert sys.C[0, CL_STATE.index("x")] == 1.0 and np.all(sys.D == 0)
    dc = control.dcgain(sys)
    assert dc[DEFAULT_OUTPUTS.index("x"), layout.REF.index("x_r")] == pytest.approx(1.0, abs=1e-6)
    lagged = closed_loop_statespace("banked", params, motor_tau_s=0.05, outputs=("psi", "motor1"))
    assert list(lagged.state_labels) == list(CL_STATE + MOTOR_STATE) and lagged.nstates == 20
    assert list(lagged.output_labels) == ["psi", "motor1"]
    with pytest.raises(ValueError, match="unknown output"):
        closed_loop_statespace("hover", params, outputs=("altitude",))


@pytest.mark.parametrize("ext", [".npz", ".mat"])
def test_save_round_trip(params, tmp_path, ext):
    sys = closed_loop_statespace("forward", params, motor_tau_s=0.025)
    path = save_state_space(tmp_path / f"cl{ext}", sys, {"trim": "forward", "motor_tau_s": 0.025})
    if ext == ".npz":
        z = np.load(path)
        a, b, c, d, dt = z["A"], z["B"], z["C"], z["D"], float(z["dt"])
        states, inputs = list(z["states"]), list(z["inputs"])
        assert str(z["trim"]) == "forward"
    else:
        z = loadmat(path)
        a, b, c, d, dt = z["A"], z["B"], z["C"], z["D"], float(z["dt"].squeeze())
        states = [str(s.squeeze()) for s in z["states"].ravel()]
        inputs = [str(s.squeeze()) for s in z["inputs"].ravel()]
        assert float(z["motor_tau_s"].squeeze()) == 0.025
    np.testing.assert_array_equal(a, sys.A)
    np.testing.assert_array_equal(b, sys.B)
    np.testing.assert_array_equal(c, sys.C)
    np.testing.assert_array_equal(d, sys.D)
    assert dt == sys.dt and states == list(sys.state_labels) and inputs == list(layout.REF)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"cl{ext}"]      # no temporary file left


def test_save_failure_leaves_nothing_and_keeps_the_old_file(params, tmp_path, monkeypatch):
    sys = closed_loop_statespace("hover", params)
    path = tmp_path / "cl.npz"
    path.write_bytes(b"previous")

    def full(*_args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("quadgen.analysis.statespace_io.os.replace", full)
    with pytest.raises(OSError, match="No space left"):
        save_state_space(path, sys)
    assert path.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cl.npz"]


def test_output_path_checks(tmp_path):
    (tmp_path / "dir.npz").mkdir()
    for bad, msg in ((tmp_path / "cl.txt", "must end in"), (tmp_path / "dir.npz", "is a folder"),
                     (tmp_path / "missing" / "cl.mat", "does not exist")):
        with pytest.raises(SaveError, match=msg):
            check_output_path(bad)
    assert check_output_path(tmp_path / "CL.MAT").name == "CL.MAT"


def test_linearize_cli_save_and_json_matrices(tmp_path, capsys):
    out = tmp_path / "hover.mat"
    assert linearize_main(["--save", str(out), "--json", "--no-tau-search"]) == 0
    rep = json.loads(capsys.readouterr().out)
    ss = rep["state_space"]
    z = loadmat(out)
    np.testing.assert_array_equal(np.array(ss["A"]), z["A"])
    np.testing.assert_array_equal(np.array(ss["B"]), z["B"])
    assert ss["states"] == list(CL_STATE) and ss["inputs"] == list(layout.REF) and ss["dt"] == rep["dt"]
    assert rep["saved"] == str(out) and "motor_lag_tolerance" not in rep
    assert np.array(ss["C"]).shape == (len(ss["outputs"]), len(ss["states"]))
    assert np.array(ss["D"]).shape == (len(ss["outputs"]), len(ss["inputs"]))


@pytest.mark.parametrize("name, msg", [("cl.csv", "must end in"), ("nowhere/cl.npz", "does not exist")])
def test_linearize_cli_bad_save_path(tmp_path, capsys, name, msg):
    assert linearize_main(["--save", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []
