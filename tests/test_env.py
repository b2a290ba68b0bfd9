"""The RL environments: gymnasium checks, the batched env, seeding, and SB3 on the single env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from quadgen.model import load_params
from quadgen.sim.learning.env import GainTuningEnv, GainTuningVecEnv, register
from quadgen.sim.reference.trajectories import CircuitTrajectory


def _short_trajectory():
    """A 6 s circuit (take-off, short circle, landing) so episodes are fast in tests."""
    return CircuitTrajectory(takeoff_s=1.5, hover1_s=0.5, circle_s=2.0, hover2_s=0.5, landing_s=1.5,
                             altitude_m=1.0, radius_m=1.0)


def test_check_env_passes():
    env = GainTuningEnv(trajectory=_short_trajectory())
    check_env(env, skip_render_check=True)


def test_registered_id_makes_the_env():
    register()
    env = gym.make("quadgen/GainTuning-v0", trajectory=_short_trajectory())
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12,) and obs.dtype == np.float32


def test_vector_env_runs_a_full_paper_episode_with_random_actions():
    env = GainTuningVecEnv(num_envs=64, scenario="nominal", seed=0)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (64, 12)
    rng = np.random.default_rng(0)
    steps, total = 0, np.zeros(64)
    while True:
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, (64, 5)))
        total += reward
        steps += 1
        assert np.all(np.isfinite(obs))
        if truncated.all():
            break
    assert steps == 900
    np.testing.assert_allclose(info["episode_reward"], total)
    assert info["rmse"].shape == (64,) and np.all(info["rmse"] > 0)
    # next-step autoreset: the call after the last step returns the initial observation
    obs2, r2, _, _, _ = env.step(np.zeros((64, 5)))
    assert np.all(r2 == 0)


def _episode(env, actions):
    env.reset(seed=11)
    out = []
    for a in actions:
        obs, r, *_ = env.step(a)
        out.append(obs)
    return np.array(out)


@pytest.mark.parametrize("scenario", ["sensor_noise", "outdoor"])
def test_seed_reproduces_and_different_seeds_differ(scenario):
    env = GainTuningVecEnv(num_envs=3, scenario=scenario, trajectory=_short_trajectory())
    actions = np.random.default_rng(1).uniform(-1, 1, (40, 3, 5))
    a, b = _episode(env, actions), _episode(env, actions)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[:, 0], a[:, 1])  # vehicles have seeds of their own


def test_stable_baselines3_td3_trains_on_the_single_env():
    import stable_baselines3 as sb3  # a test dependency (pyproject [test]), installed by `make test`
    env = GainTuningEnv(trajectory=_short_trajectory())
    model = sb3.TD3("MlpPolicy", env, learning_starts=100, batch_size=64, train_freq=1, seed=0,
                    policy_kwargs={"net_arch": [32, 32]}, verbose=0)
    model.learn(total_timesteps=300)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (5,) and np.all(np.abs(action) <= 1)


def test_squared_error_reward_option():
    env = GainTuningVecEnv(num_envs=2, trajectory=_short_trajectory(), reward="squared_error")
    env.reset(seed=0)
    for _ in range(50):
        _, reward, _, _, info = env.step(np.zeros((2, 5)))
    np.testing.assert_allclose(reward, -100.0 * info["err_norm"] ** 2)
    with pytest.raises(ValueError, match="eq26"):
        GainTuningVecEnv(num_envs=1, reward="cubic")


def test_position_error_norm_of_the_true_state():
    """||r_p - p|| per vehicle; an axis with a NaN reference ("not controlled") counts 0."""
    from quadgen.sim.learning.rewards import position_error_norm

    x = np.zeros((2, 12))
    x[:, :3] = [[1.0, 2.0, -3.0], [0.0, 0.0, 0.0]]
    ref = np.zeros((2, 10))
    ref[0, :3] = [4.0, 6.0, -3.0]
    ref[1, :3] = [np.nan, 3.0, np.nan]
    np.testing.assert_allclose(position_error_norm(x, ref), [5.0, 3.0])


def test_paired_position_reward_is_of_the_position_error_against_the_reference_vehicles():
    """paired_position_squared_error: the reference action earns 0; manual earns -100 (|e_p|^2 - |e_p,ref|^2)
    of the true positions of separate flights; the manual baseline is a position RMSE."""
    from quadgen.rl.training_task import manual_baseline, rewarded_error
    from quadgen.sim.engine.runner import fly
    from quadgen.sim.learning.env import make_flight
    from quadgen.sim.learning.rewards import position_error_norm
    from quadgen.sim.scoring.metrics import rmse

    n_ref = np.array([-1.0, 0.9, 1.0, 0.9, -1.0])
    traj = _short_trajectory()
    reward = "paired_position_squared_error"
    env = GainTuningVecEnv(num_envs=2, scenario="outdoor", trajectory=traj, reward=reward, reference_action=n_ref)
    env.reset(seed=4)
    ref_rewards = [env.step(np.tile(n_ref, (2, 1)))[1] for _ in range(env.flight.episode_steps)]
    assert np.all(np.array(ref_rewards) == 0.0)
    env.step(np.zeros((2, 5)))                                     # the autoreset step
    env.reset(seed=5)
    seeds = [5 * 1_000_003 + i for i in range(2)]
    got = np.array([env.step(np.zeros((2, 5)))[1] for _ in range(env.flight.episode_steps)])
    flight = make_flight(None, "outdoor", traj, 2, "c")
    man = fly(flight, seeds)
    refl = fly(flight, seeds, policy=lambda obs: np.tile(n_ref, (len(obs), 1)))
    e_man, e_ref = (position_error_norm(lg.x[1:], lg.ref[1:]) for lg in (man, refl))
    np.testing.assert_allclose(got, -100.0 * (e_man**2 - e_ref**2), rtol=1e-9, atol=1e-12)
    assert np.abs(got).max() > 0 and not np.allclose(e_man, man.agent_err)
    np.testing.assert_array_equal(rewarded_error(reward, man), e_man)
    np.testing.assert_array_equal(rewarded_error("paired_squared_error", man), man.agent_err)
    _, manual_rmse = manual_baseline(load_params(), "nominal", 2, 0, reward, n_ref.tolist())
    nominal = fly(make_flight(None, "nominal", "paper", 2, "c"), [0, 1])
    assert manual_rmse == pytest.approx(float(np.mean(rmse(position_error_norm(nominal.x[1:], nominal.ref[1:]).T))))


def test_paired_reward_is_the_squared_error_minus_the_reference_vehicles():
    """Same seeds, same disturbances: flying the reference action earns exactly 0 at every step, and
    any other policy earns -100 (e^2 - e_ref^2) against a separate flight of the reference gains."""
    from quadgen.sim.engine.runner import fly
    from quadgen.sim.learning.env import make_flight

    n_ref = np.array([-1.0, 0.9, 1.0, 0.9, -1.0])
    traj = _short_trajectory()
    env = GainTuningVecEnv(num_envs=2, scenario="outdoor", trajectory=traj, reward="paired_squared_error",
                           reference_action=n_ref)
    env.reset(seed=4)
    rewards = []
    while True:
        _, reward, _, truncated, info = env.step(np.tile(n_ref, (2, 1)))
        rewards.append(reward)
        if truncated.all():
            break
    assert np.all(np.array(rewards) == 0.0)
    env.reset(seed=5)
    seeds = [5 * 1_000_003 + i for i in range(2)]
    manual_rewards = [env.step(np.zeros((2, 5)))[1] for _ in range(env.flight.episode_steps)]
    flight = make_flight(None, "outdoor", traj, 2, "c")
    e_manual = fly(flight, seeds).agent_err
    e_ref = fly(flight, seeds, policy=lambda obs: np.tile(n_ref, (len(obs), 1))).agent_err
    np.testing.assert_allclose(np.array(manual_rewards), -100.0 * (e_manual**2 - e_ref**2), rtol=1e-9, atol=1e-12)
    assert np.abs(np.array(manual_rewards)).max() > 0
    with pytest.raises(ValueError, match="reference_action must be 5 numbers"):
        GainTuningVecEnv(num_envs=1, reward="paired_squared_error", reference_action=[2.0, 0, 0, 0, 0])
