"""Domain randomisation: the draws follow the [randomize] table (ranges and means over many episodes),
reach the flight (disturbance, plant, references), are reproducible from the seeds, are recorded in
the checkpoint, and a config without the table trains exactly as before."""

from __future__ import annotations

import json

import numpy as np
import pytest

from quadgen.cli import main
from quadgen.model import layout
from quadgen.model.motor import motor_lag_factor
from quadgen.rl.config import ConfigError, config_from_dict, load_train_config
from quadgen.sim.conditions.scenarios import get_scenario
from quadgen.sim.learning.env import GainTuningVecEnv
from quadgen.sim.learning.randomize import PARTS, DomainRandomizer, randomize_from_dict
from quadgen.sim.reference.trajectories import get_trajectory

FULL = {"scenario": "outdoor", "part_probability": 0.5, "magnitude": [0.5, 1.5], "wind_speed_mps": [0.0, 6.0],
        "wind_towards_deg": [0.0, 360.0], "motor_tau_s": [0.0, 0.05], "mass": [-0.2, 0.2], "inertia": [-0.3, 0.3],
        "trajectories": ["paper", "circle", "figure8", "waypoints"], "yaw_follows_path": 0.5,
        "radius_m": [2.0, 8.0], "speed_mps": [0.5, 3.0], "size_m": [3.0, 8.0], "legs": [3, 6]}
N = 4000


def _uniform_ok(values, lo, hi, n=N):
    values = np.asarray(values, dtype=float)
    se = (hi - lo) / np.sqrt(12 * values.size)
    assert values.min() >= lo and values.max() <= hi
    assert values.min() < lo + 0.01 * (hi - lo) and values.max() > hi - 0.01 * (hi - lo)   # the whole range
    assert abs(values.mean() - (lo + hi) / 2) < 5 * se, (values.mean(), lo, hi)
    assert abs(values.std() - (hi - lo) / np.sqrt(12)) < 0.05 * (hi - lo)                  # uniform spread


@pytest.fixture(scope="module")
def draw(params):
    r = DomainRandomizer(randomize_from_dict(FULL), params, get_scenario("nominal"), get_trajectory("paper"))
    return r, r.draw(range(10**6, 10**6 + N), tables=False)


def test_distributions_match_the_table(draw, params):
    _, d = draw
    _uniform_ok(d.wind_speed_mps, 0.0, 6.0)
    _uniform_ok(d.wind_towards_deg, 0.0, 360.0)
    _uniform_ok(d.motor_tau_s, 0.0, 0.05)
    _uniform_ok(d.mass_factor, 0.8, 1.2)
    _uniform_ok(d.inertia_factor, 0.7, 1.3)
    wind = d.overrides.mean_wind_ned
    np.testing.assert_allclose(np.hypot(wind[:, 0], wind[:, 1]), d.wind_speed_mps, atol=1e-12)
    np.testing.assert_allclose(np.degrees(np.arctan2(wind[:, 1], wind[:, 0])) % 360, d.wind_towards_deg % 360,
                               atol=1e-9)
    # parts of outdoor on with probability 0.5 each, magnitudes x U(0.5, 1.5) where on, 0 where off
    for part, names in PARTS.items():
        on = d.parts_on[part]
        if part == "external_force":      # off in outdoor: never on
            assert not on.any()
            continue
        if part != "drag":                # drag is also put on for every vehicle with wind
            assert abs(on.mean() - 0.5) < 5 * np.sqrt(0.25 / N), part
        for name in names:
            f = d.overrides.factors[name]
            assert np.all(f[~on] == 0.0)
            if part != "drag":
                _uniform_ok(f[on], 0.5, 1.5)
    assert d.parts_on["drag"].all()      # the mean wind is drawn for every vehicle
    # trajectories: four families, equally likely; their parameters in range
    fam = np.array(d.families)
    for name in FULL["trajectories"]:
        assert abs(np.mean(fam == name) - 0.25) < 5 * np.sqrt(0.1875 / N), name
    moving = [p for p in d.trajectory_params if p["family"] != "paper"]
    assert abs(np.mean([p["yaw"] == "path" for p in moving]) - 0.5) < 0.05
    _uniform_ok([p["speed_mps"] for p in moving], 0.5, 3.0)
    _uniform_ok([p["radius_m"] for p in moving if p["family"] == "circle"], 2.0, 8.0)
    _uniform_ok([p["length_m"] for p in moving if p["family"] == "figure8"], 3.0, 8.0)
    legs = [p["legs"] for p in moving if p["family"] == "waypoints"]
    assert set(legs) == {3, 4, 5, 6} and abs(np.mean(legs) - 4.5) < 0.15
    assert all(t.duration == 45.0 for t in d.trajectories)
    # plant: mass and inertia factors on the model's P
    P, model = d.plant_P, params.to_vector()
    np.testing.assert_allclose(P[:, layout.PARAMS.index("m")], model[layout.PARAMS.index("m")] * d.mass_factor)
    for name in ("Ixx", "Iyy", "Izz"):
        np.testing.assert_allclose(P[:, layout.PARAMS.index(name)], model[layout.PARAMS.index(name)] * d.inertia_factor)


def test_draws_are_per_vehicle_and_reproducible(draw):
    r, d = draw
    again = r.draw([10**6 + 5, 10**6 + 6], tables=False)
    assert again.wind_speed_mps.tolist() == d.wind_speed_mps[5:7].tolist()
    assert again.trajectory_params == d.trajectory_params[5:7]


def test_the_draw_reaches_the_flight(params):
    env = GainTuningVecEnv(num_envs=4, randomize=FULL, reward="paired_squared_error")
    env.reset(seed=3)
    d, f = env.last_draw, env.flight
    for flight in (f, env.reference):
        np.testing.assert_array_equal(flight.disturbance.mean_wind_ned, d.overrides.mean_wind_ned)
        np.testing.assert_allclose(flight.disturbance.lag[:, 0], motor_lag_factor(f.dt, d.motor_tau_s))
        np.testing.assert_array_equal(flight.plant_P, d.plant_P)
        assert flight.mismatch
    disturbance, _, _ = f.disturbance.step(f.dt, np.full(4, 2.0), np.ones(4))
    np.testing.assert_allclose(disturbance[:, 3], get_scenario("outdoor").drag_xy * d.overrides.factors["drag_xy"])
    np.testing.assert_allclose(disturbance[:, 5], get_scenario("outdoor").rotor_inertia
                               * d.overrides.factors["rotor_inertia"])
    t = np.arange(f.ref_table.shape[0]) * f.dt
    for i, traj in enumerate(d.trajectories):
        np.testing.assert_array_equal(f.ref_table[:, i], traj.reference_table(t))
    first = d.wind_speed_mps.copy()
    steps = 0
    while True:
        _, _, term, trunc, info = env.step(np.zeros((4, 5)))
        steps += 1
        if term.any() or trunc.any():
            break
    assert steps == 900 and not term.any() and np.all(np.isfinite(info["rmse"]))
    env.step(np.zeros((4, 5)))          # the autoreset step: a new episode, new draws
    assert not np.array_equal(env.last_draw.wind_speed_mps, first)


def test_without_the_table_the_env_is_unchanged(params):
    """No [randomize] (the shipped default, an empty table): the very same flights as before."""
    from quadgen.rl.training_task import env_factory

    cfg = load_train_config()
    assert cfg.randomize == {} and config_from_dict({"randomize": {}}).randomize == {}
    env = env_factory(params, "sensor_noise", "eq26", cfg)(3)
    assert env.randomizer is None
    plain = GainTuningVecEnv(num_envs=3, scenario="sensor_noise", params=params)
    obs = [e.reset(seed=5)[0] for e in (env, plain)]
    rng = np.random.default_rng(0)
    for _ in range(40):
        actions = rng.uniform(-1, 1, (3, 5))
        a, b = env.step(actions), plain.step(actions)
        obs.append((a[0], b[0]))
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(obs[0], obs[-1][0])


BAD = [
    ({"wind": [0, 6]}, "unknown key 'randomize.wind'"),
    ({"mass": [0.2, -0.2]}, "low is above high"),
    ({"mass": [-1.5, 0.2]}, "must not go below"),
    ({"motor_tau_s": 0.05}, "'randomize.motor_tau_s' must be [low, high]"),
    ({"wind_speed_mps": [-1, 6]}, "must not go below 0"),
    ({"trajectories": ["paper", "spiral"]}, "unknown family 'spiral'"),
    ({"part_probability": 1.5}, "'randomize.part_probability' must be a probability"),
    ({"legs": [2.5, 4]}, "whole numbers"),
    ({"scenario": "storm"}, "unknown scenario 'storm'"),
    ({"scenario": {"mean_wind": True}}, "rotor drag is off"),
    ({"conditions": ["none", "engine_fire"]}, "unknown condition 'engine_fire'"),
    ({"conditions": []}, "'randomize.conditions' must be a list"),
]


@pytest.mark.parametrize(("table", "match"), BAD)
def test_bad_tables(tmp_path, table, match):
    import tomli_w

    path = tmp_path / "config.toml"
    path.write_text(tomli_w.dumps({"randomize": table}))
    with pytest.raises(ConfigError) as info:
        load_train_config(path)
    assert match in str(info.value) and str(path) in str(info.value) and "\n" not in str(info.value)


def test_training_records_the_table_in_the_checkpoint(tmp_path, capsys, monkeypatch):
    """A one-second training run with a [randomize] table: the run's config.toml and its checkpoint hold
    the normalised table (the scenario as its full table), and a resume reads it back unchanged."""
    import torch

    monkeypatch.chdir(tmp_path)
    config = tmp_path / "robust.toml"
    config.write_text('num_envs = 4\n[randomize]\nscenario = "wind"\nwind_speed_mps = [0.0, 6.0]\n'
                      'mass = [-0.2, 0.2]\ntrajectories = ["paper", "circle"]\n')
    out = tmp_path / "run"
    assert main(["train", "--config", str(config), "--max-wall-s", "1", "--no-progress", "--out", str(out)]) == 0
    capsys.readouterr()
    expected = load_train_config(config).randomize
    assert expected["scenario"]["name"] == "wind" and expected["wind_speed_mps"] == [0.0, 6.0]
    assert load_train_config(out / "config.toml").randomize == expected
    ckpt = torch.load(out / "last.pt", map_location="cpu", weights_only=False)
    assert ckpt["config"]["randomize"] == expected
    assert json.loads(json.dumps(expected)) == expected      # plain data, TOML- and JSON-able


def test_conditions_change_in_turn_per_episode_for_the_paired_reference_too(params):
    """randomize.conditions: episode e flies conditions[e % len]; the reference vehicles of the paired
    reward fly the same drawn change (the same seeds); a weak motor then loses its thrust in flight."""
    from quadgen.sim.conditions.changes import draw as change_draw

    env = GainTuningVecEnv(num_envs=3, randomize={"conditions": ["none", "weak_motor"]},
                           reward="paired_squared_error")
    env.reset(seed=2)
    assert env.flight.changes is None and env.reference.changes is None
    while not env.step(np.zeros((3, 5)))[3].any():
        pass
    env.step(np.zeros((3, 5)))                                   # the autoreset: episode 1
    for f in (env.flight, env.reference):
        assert f.changes is not None and f.changes.name == "weak_motor"
        np.testing.assert_array_equal(f.change_draw.at_s, env.flight.change_draw.at_s)
    seeds = env._seeds()
    expected = change_draw(env.flight.changes, [s - env.num_envs for s in seeds])  # the episode's own seeds
    np.testing.assert_array_equal(env.flight.change_draw.at_s, expected.at_s)
    while env.flight.agent_k * params.agent.period_s < float(env.flight.change_draw.at_s.max()) + 1.0:
        env.step(np.zeros((3, 5)))
    cols = [layout.DIST.index(m) for m in layout.MOTOR_LOSS]
    loss = env.flight.disturbance._d_const[:, cols]
    assert np.all(loss.max(axis=1) >= 0.1 - 1e-12) and np.all(np.sort(loss, axis=1)[:, :3] == 0.0)
