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


def misordered_fish(result) -> int:
    """Fish whose successor around the circle at the episode's end is not their slot's successor."""
    import numpy as np

    f = result.formation
    rel = result.poses[-1, :, :2] - np.asarray(f.centre_cm)
    order = np.argsort(np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * np.pi))
    slots = np.argsort(np.mod(np.asarray(f.slot_angles_rad), 2 * np.pi))
    succ, slot_succ = np.empty(len(order), int), np.empty(len(order), int)
    succ[order], slot_succ[slots] = np.roll(order, -1), np.roll(slots, -1)
    return int((succ != slot_succ).sum())


def test_thirty_fish_out_of_order_stay_so_with_the_default_and_recover_with_mixed_rounds():
    """Selection seed 20008 (docs/learning.md, "Mixed rounds"): the 3-fish recipe keeps 7 fish out of their
    slots' cyclic order to the end; the policy trained on 3- and 5-fish rounds restores the order."""
    runs = {name: run_episode(load_policy(name), 30, 1500, seed=20008, radius_cm=90.0)
            for name in ("default", "mixed", "classical")}  # fmt: skip
    assert misordered_fish(runs["default"]) >= 4 and runs["default"].rows()[1]["err_f"] > 50
    assert misordered_fish(runs["mixed"]) == misordered_fish(runs["classical"]) == 0
    steady = {name: r.rows()[1] for name, r in runs.items()}
    assert steady["mixed"]["err_f"] < 1.2 * steady["classical"]["err_f"] < steady["default"]["err_f"] / 10
    assert steady["mixed"]["collisions"] <= steady["classical"]["collisions"] < steady["default"]["collisions"]
    assert runs["mixed"].lost_fish() == 0
