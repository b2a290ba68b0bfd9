"""Conditions that change during a flight (quadgen/sim/conditions/changes.py) and the flight that flies
them (quadgen/sim/engine/flight.py): the draws, the multipliers over time, the plant and motor lag
changed under the controller at the drawn time, and bad condition files refused in one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadgen.model import layout, load_params
from quadgen.model.motor import motor_lag_factor
from quadgen.sim.conditions import changes
from quadgen.sim.engine.runner import fly
from quadgen.sim.learning.env import make_flight
from quadgen.sim.scoring.metrics import rmse

PARAMS = load_params()


def test_shipped_conditions_load_and_draw_within_their_ranges():
    names = changes.condition_names()
    assert {"payload_pickup", "payload_drop", "battery_sag", "hot_esc"} <= set(names)
    for name in names:
        cond = changes.get_condition(name)
        d = changes.draw(cond, list(range(50)))
        for i, c in enumerate(cond.changes):
            assert np.all((c.at_s[0] <= d.at_s[i]) & (d.at_s[i] <= c.at_s[1]))
            assert np.all((c.factor[0] <= d.factor[i]) & (d.factor[i] <= c.factor[1]))
        again = changes.draw(cond, list(range(50)))
        assert np.array_equal(d.at_s, again.at_s) and np.array_equal(d.factor, again.factor)  # seeded


def test_multipliers_step_and_ramp():
    step = changes.Condition("s", (changes.Change("mass", (10.0, 10.0), (1.3, 1.3)),))
    d = changes.draw(step, [0, 1])
    assert np.all(d.multipliers(9.99)["mass"] == 1.0) and np.allclose(d.multipliers(10.0)["mass"], 1.3)
    ramp = changes.Condition("r", (changes.Change("thrust", (0.0, 0.0), (0.8, 0.8), ramp_s=40.0),))
    r = changes.draw(ramp, [0])
    assert np.allclose([r.multipliers(t)["thrust"][0] for t in (0.0, 20.0, 40.0, 50.0)], [1.0, 0.9, 0.8, 0.8])


def test_pinned_fixes_every_change_at_the_far_end():
    cond = changes.pinned(changes.get_condition("payload_drop"))
    (c,) = cond.changes
    assert c.at_s == (20.0, 20.0) and c.factor == (0.7, 0.7)


@pytest.mark.parametrize("bad, match", [
    ({"change": [{"quantity": "wings", "at_s": 1.0, "factor": 1.2}]}, "quantities are"),
    ({"change": [{"quantity": "mass", "at_s": [5.0, 1.0], "factor": 1.2}]}, "low <= high"),
    ({"change": [{"quantity": "mass", "at_s": 1.0, "factor": 40.0}]}, "outside"),
    ({"change": [{"quantity": "mass", "at_s": 1.0}]}, "needs quantity, at_s and factor"),
    ({"change": []}, "at least one"),
    ({"changes": []}, "unknown key"),
])
def test_bad_conditions_refused(bad, match):
    with pytest.raises(changes.ConditionError, match=match):
        changes.condition_from_dict(bad, "bad")


def test_unreadable_condition_file_is_one_line(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[[change]\n")
    with pytest.raises(changes.ConditionError, match="cannot read condition file"):
        changes.get_condition(str(p))
    with pytest.raises(changes.ConditionError, match="unknown condition"):
        changes.get_condition("no_such_condition")


def _plant_mass(flight) -> np.ndarray:
    P = flight.plant_P if flight.plant_P is not None else np.broadcast_to(flight.backend.P, (flight.num_envs, -1))
    return np.broadcast_to(P, (flight.num_envs, layout.N_PARAMS))[:, layout.PARAMS.index("m")]


def test_the_plant_changes_at_the_drawn_time_and_not_before():
    """A payload drop at 20 s: identical to the unchanged flight up to 20 s, the plant's mass 0.7 m
    after (the controller's P untouched), and a different flight from there on."""
    cond = changes.pinned(changes.get_condition("payload_drop"))
    seeds = [3, 4]
    plain = fly(make_flight(PARAMS, "nominal", "paper", 2, "c"), seeds)
    flight = make_flight(PARAMS, "nominal", "paper", 2, "c")
    flight.set_changes(cond)
    changed = fly(flight, seeds)
    k = int(round(20.0 / PARAMS.agent.period_s))
    assert np.array_equal(plain.x[:k + 1], changed.x[:k + 1])
    assert not np.allclose(plain.x[k + 2:], changed.x[k + 2:])
    assert np.allclose(_plant_mass(flight), 0.7 * PARAMS.vehicle.m)
    assert np.asarray(flight.backend.P)[layout.PARAMS.index("m")] == PARAMS.vehicle.m
    # a second episode starts on the unchanged vehicle again
    again = fly(flight, seeds)
    assert np.array_equal(again.x, changed.x)


def test_battery_sag_is_less_thrust_for_the_same_command():
    """eta = 0.8 from the start: the plant has m / 0.8 and I / 0.8; the vehicle hovers lower on the
    take-off (less acceleration for the same thrust) than the unchanged one."""
    cond = changes.Condition("sag", (changes.Change("thrust", (0.0, 0.0), (0.8, 0.8)),))
    flight = make_flight(PARAMS, "nominal", "paper", 1, "c")
    flight.set_changes(cond)
    log = fly(flight, [0])
    P = np.asarray(flight.plant_P).reshape(-1)
    for name in ("m", "Ixx", "Iyy", "Izz"):
        assert np.isclose(P[layout.PARAMS.index(name)], getattr(PARAMS.vehicle, name) / 0.8)
    plain = fly(make_flight(PARAMS, "nominal", "paper", 1, "c"), [0])
    k = int(round(2.0 / PARAMS.agent.period_s))
    assert -log.x[k, 0, 2] < -plain.x[k, 0, 2]  # NED: lower after 2 s of climbing


def test_hot_esc_grows_the_motor_lag_under_the_controller():
    """50 ms doubled over 10 s from 17.5 s: the lag factor of 100 ms at the end, 50 ms before."""
    cond = changes.pinned(changes.get_condition("hot_esc"), factor=2.0)
    flight = make_flight(PARAMS, "motor_lag50", "paper", 2, "c")
    flight.set_changes(cond)
    flight.reset([0, 1])
    for _ in range(int(round(17.0 / PARAMS.agent.period_s))):
        flight.agent_step(np.tile(flight.manual_gains, (2, 1)))
    assert np.allclose(flight.disturbance.lag[:, 0], motor_lag_factor(PARAMS.controller.dt, np.full(2, 0.05)))
    log = fly(flight, [0, 1])
    assert np.allclose(flight.disturbance.lag[:, 0], motor_lag_factor(PARAMS.controller.dt, np.full(2, 0.1)))
    assert not log.diverged.any() and np.all(np.isfinite(rmse(log.agent_err.T)))


def test_simulate_flies_a_condition_and_refuses_a_bad_one(tmp_path, capsys):
    from quadgen.cli import main
    assert main(["simulate", "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert main(["simulate", "--json", "--condition", "payload_drop", "--seed", "3"]) == 0
    dropped = json.loads(capsys.readouterr().out)
    assert dropped["condition"] == "payload_drop" and dropped["rmse"] != plain["rmse"]
    assert plain["paper_task"] and not dropped["paper_task"]  # a changing vehicle is not the paper's task
    bad = tmp_path / "bad.toml"
    bad.write_text('[[change]]\nquantity = "wings"\nat_s = 1.0\nfactor = 1.2\n')
    assert main(["simulate", "--condition", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "quadgen simulate: error:" in err[0] and "quantities are" in err[0]


def test_a_lost_share_of_one_motor_is_its_thrust_and_its_torques():
    """plant_rhs with loss_i: the same as commanding (1 - loss_i) T_i of a healthy motor.  Motor 1 (PX4
    Quad-X: front right, counter-clockwise) weaker: the right side loses lift, so the vehicle rolls
    right wing down (p_dot > 0, FRD), the front loses lift, nose down (q_dot < 0), and the reaction
    torque of its counter-clockwise rotor (clockwise on the airframe: positive yaw in FRD) is smaller,
    so it yaws counter-clockwise (r_dot < 0)."""
    import casadi as ca

    from quadgen.model.functions import build
    reg = build(PARAMS)
    x = np.zeros(layout.N_STATE)
    hover = np.full(4, PARAMS.vehicle.m * PARAMS.vehicle.g / 4)
    d = np.zeros(layout.N_DIST)
    d[layout.DIST.index("loss_1")] = 0.2
    weak = np.array(reg["plant_rhs"](x, hover, d)).ravel()
    same = np.array(reg["plant_rhs"](x, hover * np.array([0.8, 1, 1, 1]), np.zeros(layout.N_DIST))).ravel()
    assert np.allclose(weak, same, atol=1e-12)
    pdot, qdot, rdot = weak[9:12]
    # eq (5): M_p = arm (T2 + T3 - T1 - T4), M_q = arm (T1 + T3 - T2 - T4), M_r = cD_cL (T1 + T2 - T3 - T4)
    assert pdot > 0 and qdot < 0 and rdot < 0
    assert ca.DM(weak).shape[0] == layout.N_STATE


def test_weak_motor_condition_draws_a_motor_and_sets_its_loss():
    """weak_motor: one motor per vehicle (drawn from its seed, all four appear), its loss 1 - factor
    from the drawn time on, the other three healthy; the flight stays bit for bit the unchanged one
    before and flies on without diverging after."""
    cond = changes.get_condition("weak_motor")
    d = changes.draw(cond, list(range(40)))
    assert set(d.motor[0]) == {0, 1, 2, 3}
    f = d.motor_thrust(100.0)
    assert np.allclose(np.sort(f, axis=1)[:, 1:], 1.0) and np.allclose(f.min(axis=1), d.factor[0])
    assert np.all(d.motor_thrust(0.0) == 1.0) and "motor_thrust" not in d.multipliers(50.0)
    pin = changes.pinned(cond)
    assert pin.changes[0].motor == 0 and pin.changes[0].factor == (0.75, 0.75)
    seeds = [5, 6]
    plain = fly(make_flight(PARAMS, "nominal", "paper", 2, "c"), seeds)
    flight = make_flight(PARAMS, "nominal", "paper", 2, "c")
    flight.set_changes(pin)
    log = fly(flight, seeds)
    k = int(round(20.0 / PARAMS.agent.period_s))
    assert np.array_equal(plain.x[:k + 1], log.x[:k + 1]) and not np.allclose(plain.x[k + 2:], log.x[k + 2:])
    loss = flight.disturbance.step(0.0, np.zeros(2), np.zeros(2))[0][:, 9:13]
    drawn = flight.change_draw.motor[0]
    assert np.allclose(loss[np.arange(2), drawn], 0.25) and np.count_nonzero(loss) == 2
    assert not log.diverged.any()
    flight.reset(seeds)                         # a new episode: healthy motors again until the change
    assert np.all(flight.disturbance.step(0.0, np.zeros(2), np.zeros(2))[0][:, 9:13] == 0.0)


@pytest.mark.parametrize("bad, match", [
    ({"change": [{"quantity": "motor_thrust", "at_s": 1.0, "factor": 1.2}]}, "factor <= 1"),
    ({"change": [{"quantity": "motor_thrust", "at_s": 1.0, "factor": 0.8, "motor": 5}]}, "motor 1-4"),
    ({"change": [{"quantity": "mass", "at_s": 1.0, "factor": 1.2, "motor": 2}]}, "motor_thrust only"),
    ({"change": [{"quantity": "motor_thrust", "at_s": 1.0, "factor": 0.8, "motor": "front"}]}, "motor must be"),
])
def test_bad_motor_changes_refused(bad, match):
    with pytest.raises(changes.ConditionError, match=match):
        changes.condition_from_dict(bad, "bad")


def test_wind_changes_scale_and_turn_the_mean_wind_under_the_controller():
    """wind: before the change the flight is the unchanged one (doubles, turns) or calm (starts); after
    it the disturbance's mean wind is the episode's scaled by the factor and turned clockwise by the
    drawn angle, and the wind columns of the plant disturbance carry it."""
    seeds = [2, 3]
    plain = fly(make_flight(PARAMS, "wind", "paper", 2, "c"), seeds)
    flight = make_flight(PARAMS, "wind", "paper", 2, "c")
    base = None
    for name, speed, turn in (("wind_doubles", 2.2, 0.0), ("wind_turns", 1.0, np.pi)):
        flight.set_changes(changes.pinned(changes.get_condition(name)))
        log = fly(flight, seeds)
        base = flight._base_wind if base is None else base
        k = int(round(17.5 / PARAMS.agent.period_s))
        assert np.array_equal(plain.x[:k + 1], log.x[:k + 1]) and not np.allclose(plain.x[k + 2:], log.x[k + 2:])
        c, s = np.cos(turn), np.sin(turn)
        want = speed * np.column_stack([c * base[:, 0] - s * base[:, 1], s * base[:, 0] + c * base[:, 1], base[:, 2]])
        assert np.allclose(flight.disturbance.mean_wind_ned, want) and not log.diverged.any()
    # calm until it starts: the plant's wind is the unchanged flight's less the mean wind, turbulence and
    # gusts as drawn, everything else the same (both at their first step, given the same altitude and speed)
    still = make_flight(PARAMS, "wind", "paper", 2, "c")
    still.reset(seeds)
    flight.set_changes(changes.pinned(changes.get_condition("wind_starts")))
    flight.reset(seeds)
    flight.agent_step(np.tile(flight.manual_gains, (2, 1)))
    assert np.allclose(flight.disturbance.mean_wind_ned, 0.0)
    flight.reset(seeds)
    flight._apply_changes()
    alt, speed = np.full(2, 2.0), np.full(2, 3.0)
    d_still, d_calm = (f.disturbance.step(0.0, alt, speed)[0] for f in (still, flight))
    assert np.allclose(d_still[:, 0:3] - d_calm[:, 0:3], base) and np.array_equal(d_still[:, 3:], d_calm[:, 3:])


@pytest.mark.parametrize("bad, match", [
    ({"change": [{"quantity": "wind", "at_s": 1.0, "factor": 1.0, "turn_deg": 400.0}]}, "turn_deg"),
    ({"change": [{"quantity": "wind", "at_s": 1.0, "factor": 1.0, "initial": -1.0}]}, "initial"),
    ({"change": [{"quantity": "mass", "at_s": 1.0, "factor": 1.2, "initial": 0.0}]}, "for wind only"),
])
def test_bad_wind_changes_refused(bad, match):
    with pytest.raises(changes.ConditionError, match=match):
        changes.condition_from_dict(bad, "bad")
