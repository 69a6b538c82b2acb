"""The Stable-Baselines3 VecEnv over the batched pool: one fish one env, the pool's own episodes and rewards."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the VecEnv adapter needs stable-baselines3 (the dev and sb3 extras)")

from agents.learn.vec_env import PoolVecEnv  # noqa: E402
from simhub import Pool  # noqa: E402


def test_each_fish_is_an_env_and_sees_what_the_pool_computes():
    env = PoolVecEnv(n_pools=4, n_fish=3, seed=7)
    obs = env.reset()
    pool = Pool(3, n_envs=4, seed=7)
    assert obs.shape == (12, 11) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs, pool.reset().reshape(12, 11).astype(np.float32))
    actions = np.arange(12) % 15
    obs, rewards, dones, infos = env.step(actions)
    result = pool.step(actions.reshape(4, 3))
    np.testing.assert_array_equal(rewards, result.reward.reshape(-1).astype(np.float32))
    np.testing.assert_array_equal(obs, result.obs.reshape(12, 11).astype(np.float32))
    assert not dones.any() and env.observation_space.contains(obs[0])


def test_episodes_end_together_truncated_and_the_next_one_starts():
    env = PoolVecEnv(n_pools=2, n_fish=3, seed=1, inputs="features")
    first = env.reset()
    for k in range(300):
        obs, _, dones, infos = env.step(np.full(env.num_envs, 7))
        assert dones.all() == (k == 299)
    assert all(i["TimeLimit.truncated"] and i["terminal_observation"].shape == (13,) for i in infos)
    assert not np.array_equal(obs, first)  # a new episode, not the old one again


def test_seeded_resets_repeat_and_unseeded_envs_differ():
    env = PoolVecEnv(n_pools=2, n_fish=3)
    env.seed(5)
    a = env.reset()
    env.seed(5)
    assert np.array_equal(a, env.reset())
    assert not np.array_equal(PoolVecEnv(2, 3).reset(), PoolVecEnv(2, 3).reset())


def test_an_sb3_algorithm_trains_on_it():
    from stable_baselines3 import PPO

    env = PoolVecEnv(n_pools=4, n_fish=3, seed=0, inputs="features")
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=2 * 32 * env.num_envs)
    actions, _ = model.predict(env.reset(), deterministic=True)
    assert actions.shape == (12,) and ((0 <= actions) & (actions < 15)).all()
