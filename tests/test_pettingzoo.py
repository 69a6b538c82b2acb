"""simhub.parallel_env meets PettingZoo's ParallelEnv API."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import simhub


@pytest.mark.parametrize("options", [{"n_fish": 3}, {"n_fish": 4, "radius_cm": 80.0}, {"n_fish": 2}])
def test_parallel_api(options):
    parallel_api_test(simhub.parallel_env(seed=0, **options), num_cycles=400)


def test_episode_is_300_steps_and_spaces_are_the_papers():
    env = simhub.parallel_env(n_fish=3, seed=2)
    obs, _ = env.reset(seed=2)
    assert env.observation_space("fish_0").shape == (11,)
    assert env.action_space("fish_0").n == 15
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    steps = 0
    while env.agents:
        _, rewards, _, truncations, _ = env.step({a: 7 for a in env.agents})
        steps += 1
        assert all(r <= 0 for r in rewards.values())
    assert steps == 300 and all(truncations.values())


def test_reset_with_a_seed_repeats_the_episode():
    env = simhub.parallel_env(n_fish=3)
    first, _ = env.reset(seed=11)
    env.step({a: 3 for a in env.agents})
    again, _ = env.reset(seed=11)
    assert all(np.array_equal(first[a], again[a]) for a in first)


def test_unseeded_envs_are_different_and_render_mode_is_declared():
    """PettingZoo's convention, which SuperSuit and SB3 rely on: seed=None means unseeded, not seed 0."""
    a, b = simhub.parallel_env(n_fish=3), simhub.parallel_env(n_fish=3)
    obs_a, _ = a.reset()
    obs_b, _ = b.reset()
    assert not np.array_equal(obs_a["fish_0"], obs_b["fish_0"])
    assert a.render_mode is None and a.render() is None
    with pytest.raises(simhub.ShoalError, match="render_mode"):
        simhub.parallel_env(n_fish=3, render_mode="human")
