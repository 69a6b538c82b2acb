"""The neighbour rule a policy was trained with ('nearest', the paper's, or 'ring') follows it into evaluation."""

from dataclasses import replace

import numpy as np
import pytest

from agents.classical import ClassicalController
from agents.learn.settings import TrainSettings
from simhub.config import TaskConfig
from simhub.core import Pool
from simhub.episode import run_episodes
from simhub.errors import ShoalError


class RingClassical(ClassicalController):
    """The classical controller declaring, as a policy file does, that it observes its slot neighbours."""

    meta = {"neighbours": "ring"}


def test_the_training_task_takes_the_neighbour_rule_and_refuses_an_unknown_one():
    assert TrainSettings().task().neighbours == "nearest"
    assert TrainSettings(neighbours="ring").task().neighbours == "ring"
    with pytest.raises(ShoalError, match="neighbours"):
        TrainSettings(neighbours="closest").task()


def test_an_evaluation_observes_with_the_policys_own_rule_unless_a_task_is_given():
    def actions(policy, task=None):
        return np.stack([r.actions for r in run_episodes(policy, 5, 60, episodes=3, seed=7, task=task)])

    ring = actions(RingClassical())
    assert np.array_equal(ring, actions(ClassicalController(), TaskConfig(neighbours="ring")))
    assert not np.array_equal(ring, actions(ClassicalController()))  # the rule changes what the fish see
    assert np.array_equal(actions(RingClassical(), TaskConfig()), actions(ClassicalController()))


def test_a_reward_counting_slot_neighbours_changes_the_reward_not_what_the_fish_see():
    def first_step(task):
        pool = Pool(5, n_envs=8, seed=3, task=task)
        pool.reset()
        return pool.obs.copy(), pool.step(np.zeros((8, 5), dtype=np.int64)).reward

    nearest = TaskConfig(reward_from="true", slot_sampling="random_arcs", unordered_start_fraction=1.0)
    ring = replace(nearest, reward_neighbours="ring")
    (obs_n, r_n), (obs_r, r_r) = first_step(nearest), first_step(ring)
    assert np.array_equal(obs_n, obs_r)
    assert not np.array_equal(r_n, r_r)
    _, r_seen_ring = first_step(replace(nearest, neighbours="ring"))  # the same poses, observed by slot neighbours
    assert np.array_equal(r_r, r_seen_ring)
    assert TrainSettings(reward_neighbours="ring").task().reward_neighbours == "ring"


def test_a_slot_neighbour_reward_needs_the_reward_from_true_poses():
    with pytest.raises(ShoalError, match="reward_neighbours 'ring' needs reward_from 'true'"):
        TaskConfig(reward_neighbours="ring")
