"""The stability certificate over the action box: keys, consistency with single-point linearisation,
the bisection on a, a plainly reported instability, and the ``quadgen certify`` CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadgen.analysis.certify import (
    BoxEvaluator,
    action_points,
    certify,
    certify_point,
    gains_for_actions,
)
from quadgen.analysis.linear_cli import certify_main
from quadgen.analysis.linearize import gains_from_action, linearize
from quadgen.analysis.trim import TRIM_NAMES, TrimError, trim_point
from quadgen.model import layout
from quadgen.model.params import params_from_dict

KEYS = ("worst_spectral_radius", "min_damping", "min_gain_margin_db", "min_phase_margin_deg", "max_safe_a")


@pytest.fixture(scope="module")
def coarse(params):
    return certify(params, grid=3, lmi=False)


def test_certificate_keys_and_values(coarse):
    assert set(coarse) == set(TRIM_NAMES)
    for name, c in coarse.items():
        for k in KEYS:
            assert isinstance(c[k], float), (name, k)
        for k in ("worst_spectral_radius_at", "min_damping_at", "min_gain_margin_at", "min_phase_margin_at"):
            assert len(c[k]["action"]) == layout.N_TUNED and set(c[k]["gains"]) == set(layout.TUNED_GAINS)
        assert c["stable"] and c["verdict"].startswith("SAMPLED CHECK STABLE")
        assert 0.99 < c["worst_spectral_radius"] < 1.0
        assert 0.0 < c["min_damping"] < 1.0
        assert c["min_gain_margin_db"] > 0 and c["min_phase_margin_deg"] > 0
        assert 0.4 < c["max_safe_a"] < 1.0 and not c["max_safe_a_capped"]
        assert c["points"] == 32 + 3**5
    json.dumps(coarse)                                   # JSON-ready as is


def test_action_points():
    pts = action_points(3)
    assert pts.shape == (32 + 243, 5)
    assert np.all(np.abs(pts) <= 1)
    assert {tuple(v) for v in pts[:32]} <= {tuple(v) for v in pts[32:]}
    for bad in (1, 0, 2.5, True):
        with pytest.raises(ValueError, match="at least 2"):
            action_points(bad)


@pytest.mark.parametrize("name", ["hover", "banked"])
def test_batched_spectral_radius_matches_single_point_linearisation(params, name):
    ev = BoxEvaluator(params, name)
    actions = action_points(2)[:6]
    box = ev.evaluate(actions, 0.4)
    for i, n in enumerate(actions):
        k = gains_from_action(params, n, 0.4)
        np.testing.assert_allclose(box.gains[i], k, rtol=1e-15)
        tp = trim_point(name, params, k)
        np.testing.assert_allclose(box.w[i], np.r_[tp.s, tp.ref], atol=1e-10)
        rho = linearize(tp, params).spectral_radius
        assert box.rho[i] == pytest.approx(rho, abs=1e-12)


def test_gain_law_in_certify_is_eq_22(params):
    k = gains_for_actions(params, np.array([[1.0, -1.0, 0.5, 0.0, -0.5]]), 0.4)[0]
    k0 = params.gains.to_vector()
    want = k0.copy()
    for j, i in enumerate(layout.TUNED_INDEX):
        want[i] = k0[i] * (1 + 0.4 * [1.0, -1.0, 0.5, 0.0, -0.5][j])
    np.testing.assert_allclose(k, want, rtol=1e-15)


def test_bisection_brackets_the_largest_safe_a(params, coarse):
    c = coarse["hover"]
    ev = BoxEvaluator(params, "hover")
    actions = action_points(3)
    assert ev.box_stable(actions, c["max_safe_a"])
    assert not ev.box_stable(actions, c["max_safe_a_unstable_at"])
    assert c["max_safe_a_unstable_at"] - c["max_safe_a"] <= 1e-3


def test_instability_is_reported_plainly(params):
    c = certify_point(params, "hover", grid=2, a=0.9)
    assert c["stable"] is False
    assert c["verdict"].startswith("SAMPLED CHECK UNSTABLE") and c["unstable_points"] > 0
    assert c["worst_spectral_radius"] >= 1.0
    assert c["unstable_examples"]
    assert c["max_safe_a"] < 0.9                          # the search went down from 0.9


def test_certify_bad_inputs(params):
    with pytest.raises(ValueError, match="at least 2"):
        certify(params, grid=1)
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        certify_point(params, "hover", grid=2, a=1.5)
    steep = params_from_dict({"trajectory": {"circle_s": 5.0}})
    with pytest.raises(TrimError, match="tilt limit"):
        certify(steep, grid=2)


def test_certify_cli_json(capsys):
    assert certify_main(["--grid", "2", "--json", "--no-lmi"]) == 0
    cert = json.loads(capsys.readouterr().out)
    assert set(cert) == set(TRIM_NAMES)
    for c in cert.values():
        for k in KEYS:
            assert k in c


def test_certify_cli_text(capsys):
    assert certify_main(["--grid", "2", "--margin-grid", "2", "--no-lmi", "--no-tau-search"]) == 0
    out = capsys.readouterr().out
    assert "worst rho" in out and "max safe a" in out and "certify took" in out
    assert "SAMPLED CHECK" in out and "CERTIFICATE" not in out


@pytest.mark.parametrize("argv, msg", [
    (["--grid", "1"], "at least 2"),
    (["--grid", "x"], "invalid int value"),
    (["--grid", "40"], "more than"),
    (["--params", "does-not-exist.toml"], "not found"),
    (["--motor-tau", "-0.01"], "motor time constant"),
    (["--motor-tau", "nan"], "motor time constant"),
    (["--at", "loop"], "unknown trim point"),
])
def test_certify_cli_bad_input(argv, msg, capsys):
    assert certify_main(argv) == 2
    assert msg in capsys.readouterr().err


def test_certify_cli_unreachable_trim(tmp_path, capsys):
    p = tmp_path / "steep.toml"
    p.write_text("[trajectory]\nradius_m = 7.0\ncircle_s = 5.0\n")
    assert certify_main(["--grid", "2", "--params", str(p)]) == 2
    err = capsys.readouterr().err
    assert "banked" in err and "tilt limit" in err


# --------------------------------------------------------------------------------------------------
# Motor lag over the box


def test_largest_motor_time_constant_over_the_box(params, coarse):
    """At hover the altitude loop sets the limit (its gains are not tuned, so every point of the box
    loses stability at the same tau, about 112 ms); the search brackets it."""
    from quadgen.analysis.certify import TAU_BOX_TOL

    c = coarse["hover"]
    tau, bad = c["max_safe_motor_tau_s"], c["max_safe_motor_tau_unstable_at_s"]
    assert 0.1 < tau < 0.13 and not c["max_safe_motor_tau_capped"]
    assert 0 < bad - tau <= TAU_BOX_TOL
    assert c["max_safe_motor_tau_limited_by"]["mode_state"] in ("z", "vz")
    actions = action_points(3)
    ev = BoxEvaluator(params, "hover", motor_tau_s=tau)
    assert ev.box_stable(actions, 0.4)
    ev.set_motor_tau_s(bad)
    assert not ev.box_stable(actions, 0.4)
    with pytest.raises(ValueError, match="motor states"):
        ev.set_motor_tau_s(0.0)


def test_certify_with_motor_lag(params):
    ok = certify_point(params, "hover", grid=2, motor_tau_s=0.05, lmi=False, tau_search=False, bisect=False)
    assert ok["stable"] and ok["motor_tau_s"] == 0.05 and "motor tau 0.05 s" in ok["verdict"]
    assert ok["trim"]["motor_tau_s"] == 0.05
    assert "thrust" in ok["margin_channels"]
    slow = certify_point(params, "hover", grid=2, motor_tau_s=0.2, lmi=False, tau_search=False, bisect=False)
    assert not slow["stable"] and slow["worst_spectral_radius"] > 1.0
