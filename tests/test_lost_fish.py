"""Episodes in which the previous shipped policy lost fish keep every fish with the shipped one (docs/learning.md)."""

from pathlib import Path

import pytest

from agents import load_policy
from simhub import run_episode

OLD_DEFAULT = Path(__file__).resolve().parents[1] / "docs/runtime/default-8000ep-2026-12-13.npz"
CASES = [(10002, 4, 80.0), (7017, 4, 80.0)]
"""(seed, fish, R_C): a parallel orbit against the wall, all four fish lost (docs/learning.md's figure), and the
issue's inside cut then out of reach (`shoal sim --policy default --seed 7017` of 2026-12-13)."""


@pytest.mark.parametrize(("seed", "n_fish", "radius_cm"), CASES)
def test_the_old_policy_lost_a_fish_there_and_the_shipped_one_keeps_them_all(seed, n_fish, radius_cm):
    old = run_episode(load_policy(OLD_DEFAULT), n_fish, 1500, seed=seed, radius_cm=radius_cm)
    new = run_episode(load_policy("default"), n_fish, 1500, seed=seed, radius_cm=radius_cm)
    assert old.lost_fish() >= 1
    assert new.lost_fish() == 0
    classical = run_episode(load_policy("classical"), n_fish, 1500, seed=seed, radius_cm=radius_cm)
    steady_new, steady_classical = new.rows()[1], classical.rows()[1]
    assert steady_new["err_t"] <= steady_classical["err_t"]
