"""The crowded-ring benchmark (benchmarks/crowded_ring.py): the protocol's counts, and a held policy that holds."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import crowded_ring  # noqa: E402

from agents import load_policy  # noqa: E402
from simhub.episode import run_episodes  # noqa: E402


def test_the_counts_are_the_protocols_and_the_speed_shares_sum_to_one():
    c = crowded_ring.count("classical", 12, 60.0, 2, 22000, 1.5)
    results = run_episodes(load_policy("classical"), 12, crowded_ring.STEPS, episodes=2, seed=22000, radius_cm=60.0)
    assert c["near_collisions"] == sum(r.collisions("steady") for r in results)
    assert sum(c["speed_level_shares"]) == pytest.approx(1.0) and c["hold_steps"] == 1
    assert 0.0 < c["speed_level_shares"][1] < 1.0  # the law keeps the middle speed some of the time, not always


def test_a_held_policy_decides_only_every_kth_step():
    held = crowded_ring.Held(load_policy("classical"), 4)
    results = run_episodes(held, 5, 40, episodes=1, seed=3, radius_cm=70.0)
    actions = results[0].actions  # (40, 5)
    assert all(np.array_equal(actions[k], actions[k - k % 4]) for k in range(40))
    free = run_episodes(load_policy("classical"), 5, 40, episodes=1, seed=3, radius_cm=70.0)[0].actions
    assert np.array_equal(actions[0], free[0]) and not np.array_equal(actions, free)
