"""Episodes in which the previous shipped policy lost fish keep every fish with the shipped one (docs/learning.md)."""

from pathlib import Path

import pytest

from agents import load_policy
from simhub import run_episode

OLD_DEFAULT = Path(__file__).resolve().parents[1] / "docs/runtime/default-8000ep-2026-12-13.npz"
THREE_FISH_RECIPE = Path(__file__).resolve().parents[1] / "docs/runtime/default-3fish-2026-12-15.npz"
MIXED_DEFAULT = Path(__file__).resolve().parents[1] / "docs/runtime/default-mixed-2026-12-15.npz"
"""The default from 2026-12-15 to 2026-12-22: mixed rounds, no teacher (now the untaught member of the default)."""
"""The default from 2026-12-14 to 2026-12-15: the recipe on 3-fish rounds only."""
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


def test_thirty_fish_out_of_order_stay_so_with_three_fish_training_and_recover_with_mixed_rounds():
    """Selection seed 20027 (docs/learning.md, "Mixed rounds"): the 3-fish recipe (the default until 2026-12-15)
    and the classical controller leave 8 fish out of their slots' cyclic order to the end; the shipped default,
    trained on 3- and 5-fish rounds, restores the order (of 30 such episodes it still ends 6 misordered,
    the classical controller 5: docs/learning.md)."""
    policies = {"three_fish": THREE_FISH_RECIPE, "default": "default", "classical": "classical"}
    runs = {name: run_episode(load_policy(p), 30, 1500, seed=20027, radius_cm=90.0) for name, p in policies.items()}
    assert misordered_fish(runs["three_fish"]) >= 4 and misordered_fish(runs["classical"]) >= 4
    assert misordered_fish(runs["default"]) == 0
    steady = {name: r.rows()[1] for name, r in runs.items()}
    assert 2 * steady["default"]["err_f"] < min(steady["classical"]["err_f"], steady["three_fish"]["err_f"])
    assert steady["default"]["collisions"] < steady["classical"]["collisions"] < steady["three_fish"]["collisions"]
    assert runs["default"].lost_fish() == 0


@pytest.mark.parametrize("seed", [21057, 21112])
def test_a_swapped_four_fish_group_that_rode_out_of_the_circle_stays_on_it_with_the_taught_member(seed):
    """Selection seeds 21057 and 21112 (docs/learning.md, "A teacher"): two fish swap places in the start; the
    2026-12-15 default's group then rides 4-5 cm outside and loses a fish. The shipped default (that policy merged
    with a member taught by the classical controller) keeps every fish, though the pair stays swapped."""
    old = run_episode(load_policy(MIXED_DEFAULT), 4, 1500, seed=seed, radius_cm=80.0)
    new = run_episode(load_policy("default"), 4, 1500, seed=seed, radius_cm=80.0)
    assert old.lost_fish() >= 1 and new.lost_fish() == 0
    assert new.rows()[1]["err_t"] < 0.75 * old.rows()[1]["err_t"]


SHORT_RECIPE = Path(__file__).resolve().parents[1] / "docs/runtime/short-recipe-seed7-2026-12-24.npz"
"""`shoal train --algo c2vdn --seed 7` with the 13-minute recipe of 2026-12-24 (docs/learning.md)."""
ORDINAL_RECIPE = SHORT_RECIPE.with_name("ordinal-recipe-seed7-2026-12-25.npz")
"""The same command with the taught stage's ordinal margin (2026-12-25): the same first stage, and it keeps the order
(seeds 8-10 of that recipe still swap this pair: docs/benchmarks.md, "The ordinal margin in the taught stage")."""


def test_a_ten_fish_pair_that_swaps_while_the_ring_forms_stays_swapped_with_the_13_minute_recipe():
    """Fresh seed 60049 (docs/learning.md, "A recipe in 15 minutes"): fish 8 and 9 change places in the first 100
    steps under the recipe's policies and ride swapped to the end, which carries their 10-fish err_f mean above the
    classical controller's; the classical controller, the shipped default and seed 7 of the ordinal margin keep it."""
    short = run_episode(load_policy(SHORT_RECIPE), 10, 1500, seed=60049, radius_cm=80.0)
    assert misordered_fish(short) >= 2 and short.rows()[1]["err_f"] > 100 and short.lost_fish() == 0
    for name in ("classical", "default", str(ORDINAL_RECIPE)):
        kept = run_episode(load_policy(name), 10, 1500, seed=60049, radius_cm=80.0)
        assert misordered_fish(kept) == 0 and kept.rows()[1]["err_f"] < 25, name
