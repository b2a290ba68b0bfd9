"""The static-gain baseline: CMA-ES stays in the box, never reports worse than manual, writes a file."""

from __future__ import annotations

import numpy as np
import pytest

from quadgen.model import layout
from quadgen.sim.conditions.gains_file import load_gains
from quadgen.sim.reference.trajectories import CircuitTrajectory
from quadgen.tuning.optimize_gains import optimize_static_gains
from quadgen.tuning.optimize_gains_cli import optimize_gains_main


def test_static_optimum_improves_inside_the_box(params):
    traj = CircuitTrajectory(takeoff_s=1.0, hover1_s=0.5, circle_s=3.0, hover2_s=0.5, landing_s=1.0,
                             altitude_m=1.0, radius_m=2.0)
    res = optimize_static_gains(params, "nominal", seeds=[0], popsize=6, max_iter=3, verbose=False, trajectory=traj)
    assert res.rmse <= res.manual_rmse
    assert res.change_pct < -1.0  # three generations already find better static gains on this task
    assert all(-1.0 <= v <= 1.0 for v in res.action)
    k0 = params.gains.to_vector()
    for i in layout.TUNED_INDEX:
        name = layout.GAINS[i]
        assert k0[i] * 0.6 - 1e-12 <= res.gains[name] <= k0[i] * 1.4 + 1e-12


def test_cli_writes_a_gains_file_that_loads(tmp_path, params, capsys):
    out = tmp_path / "static.toml"
    assert optimize_gains_main(["--max-iter", "1", "--popsize", "2", "--out", str(out), "--json"]) == 0
    gains = load_gains(out, params)
    integral = [layout.GAINS.index(n) for n in layout.INTEGRAL_GAINS]
    assert gains.shape == (layout.N_GAINS,) and np.all(np.delete(gains, integral) > 0)
    assert np.all(gains[integral] >= 0)
    assert '"change_pct"' in capsys.readouterr().out


def test_action_for_gains_inverts_the_gain_law(params, tmp_path):
    """The warm start of `quadgen train --init-gains`: gains -> n of eq (22) -> the same gains."""
    from quadgen.model.params import ParamsError
    from quadgen.sim.conditions.gains_file import action_for_gains, save_gains
    from quadgen.sim.learning.env import make_flight

    n = np.array([-1.0, 0.93, 0.25, -0.4, 1.0])
    flight = make_flight(params, "nominal", "paper", 1, "numpy")
    gains = flight.gains_for_action(n[None])[0]
    assert np.allclose(action_for_gains(gains, params), n, atol=1e-12)
    path = tmp_path / "g.toml"
    save_gains(path, gains)
    assert np.allclose(action_for_gains(load_gains(path, params), params), n, atol=1e-12)
    outside = gains.copy()
    outside[layout.TUNED_INDEX[4]] *= 1.5  # n = +1 -> +110 %
    with pytest.raises(ParamsError, match="outside the"):
        action_for_gains(outside, params)
    untuned = gains.copy()
    untuned[layout.GAINS.index("kP1_z")] += 1.0
    with pytest.raises(ParamsError, match="does not tune \\(kP1_z\\)"):
        action_for_gains(untuned, params)



def test_all_gains_search_moves_every_gain_within_its_span_and_respects_the_requirement():
    """--all-gains: every gain within x0.5-x2 of the controller's own, the cost never above the start's,
    a candidate the requirement refuses never chosen; the position figures of both missions and lags."""
    from quadgen.model.params import load_controller
    from quadgen.tuning.optimize_all_gains import SPAN, optimize_all_gains

    params = load_controller("cascade")
    k0 = params.gains.to_vector()
    res = optimize_all_gains(params, "nominal", seeds=[0], motor_lags_s=[0.05], popsize=4, max_iter=2,
                             verbose=False)
    assert res.cost_m <= res.start_cost_m + 1e-12 and set(res.parts_m) == {"square_lag50ms", "circle_lag50ms"}
    g = np.array([res.gains[n] for n in layout.GAINS])
    assert np.all(g >= k0 / SPAN - 1e-12) and np.all(g <= k0 * SPAN + 1e-12)
    refused = optimize_all_gains(params, "nominal", seeds=[0], motor_lags_s=[0.05], popsize=4, max_iter=2,
                                 verbose=False, feasible=lambda gains: False)
    assert refused.gains == refused.start_gains and refused.change_pct == pytest.approx(0.0)
    att, sat = res.att_err_rmse_rad, res.saturated_share        # the effort limit held (25 %, +0.01 saturation)
    assert att[1] <= att[0] * 1.25 + 1e-12 and sat[1] <= sat[0] * 1.25 + 0.01 + 1e-12


def test_cli_all_gains_writes_a_parameter_file(tmp_path, capsys):
    """The parameter file is the controller with the found gains (loads; the cascade's limits kept); bad
    --lags are one line and exit 2."""
    from quadgen.model.params import load_controller, load_params

    out = tmp_path / "all.toml"
    cascade = "quadgen/data/controllers/cascade.toml"
    assert optimize_gains_main(["--all-gains", "--params", cascade, "--max-iter", "1", "--popsize", "2",
                                "--seeds", "1", "--lags", "0.05", "--out", str(out), "--json"]) == 0
    got = load_params(out)
    assert got.controller == load_controller("cascade").controller and got.vehicle == load_controller("cascade").vehicle
    assert '"cost_m"' in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        optimize_gains_main(["--all-gains", "--lags", "0.05,-1", "--out", str(tmp_path / "x.toml")])
    assert exc.value.code == 2
