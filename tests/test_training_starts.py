"""The training starts of the batched pool: slot order, unordered and bunched episodes, as their fractions say."""

import numpy as np
import pytest

from simhub.config import TaskConfig
from simhub.core import Pool
from simhub.errors import ShoalError
from simhub.geometry import TWO_PI

N_ENVS = 4000


def cyclic_order(angles_rad: np.ndarray) -> list[tuple[int, ...]]:
    """Each environment's fish in counter-clockwise order, starting from fish 0."""
    order = np.argsort(np.mod(angles_rad, TWO_PI), axis=-1)
    return [tuple(np.roll(row, -list(row).index(0)).tolist()) for row in order]


def start_angles(pool: Pool) -> np.ndarray:
    """(B, N) angular positions of the fish around their circle's centre, rad."""
    rel = pool.xy_cm - pool.centre_cm[:, None, :]
    return np.arctan2(rel[..., 1], rel[..., 0])


def share_in_slot_order(task: TaskConfig, n_fish: int = 3) -> float:
    pool = Pool(n_fish, n_envs=N_ENVS, seed=3, task=task)
    pool.reset()
    fish = cyclic_order(start_angles(pool))
    slots = cyclic_order(pool.slot_angles_rad)
    return float(np.mean([f == s for f, s in zip(fish, slots, strict=True)]))


def test_fish_start_in_their_slots_cyclic_order_unless_a_fraction_is_unordered():
    arcs = {"slot_sampling": "random_arcs"}
    assert share_in_slot_order(TaskConfig(**arcs)) == 1.0
    # Three fish in any order are in slot order half the time: 0.5 unordered leaves 0.75 in order.
    assert share_in_slot_order(TaskConfig(**arcs, unordered_start_fraction=0.5)) == pytest.approx(0.75, abs=0.03)
    assert share_in_slot_order(TaskConfig(**arcs, unordered_start_fraction=1.0)) == pytest.approx(0.5, abs=0.03)
    assert share_in_slot_order(TaskConfig(**arcs, unordered_start_fraction=1.0), n_fish=4) < 0.25


def test_an_unordered_fraction_of_zero_draws_the_same_starts_as_before():
    a = Pool(3, n_envs=64, seed=9, task=TaskConfig(slot_sampling="random_arcs", bunched_start_fraction=0.3))
    b = Pool(3, n_envs=64, seed=9, task=TaskConfig(slot_sampling="random_arcs", bunched_start_fraction=0.3,
                                                   unordered_start_fraction=0.0))  # fmt: skip
    assert np.array_equal(a.reset(), b.reset())


def test_unordered_starts_keep_the_positions_and_change_only_who_is_where():
    """The same angular positions are drawn; an unordered episode gives them to the fish as drawn, not sorted."""
    on_circle = {"start_offset_range_cm": (0.0, 0.0)}  # no offset: no fish is clamped by a wall
    ordered = Pool(5, n_envs=256, seed=4, task=TaskConfig(**on_circle))
    unordered = Pool(5, n_envs=256, seed=4, task=TaskConfig(**on_circle, unordered_start_fraction=1.0))
    ordered.reset()
    unordered.reset()
    a, b = np.sort(np.mod(start_angles(ordered), TWO_PI)), np.sort(np.mod(start_angles(unordered), TWO_PI))
    assert np.allclose(a, b, atol=1e-9)  # the same set of positions in every episode
    assert share_in_slot_order(TaskConfig(unordered_start_fraction=1.0), n_fish=5) < 0.1


def test_bunched_episodes_start_inside_one_sector():
    pool = Pool(3, n_envs=N_ENVS, seed=5, task=TaskConfig(bunched_start_fraction=1.0))
    pool.reset()
    angles = np.sort(np.mod(start_angles(pool), TWO_PI), axis=-1)
    gaps = np.diff(np.concatenate([angles, angles[:, :1] + TWO_PI], axis=-1), axis=-1)
    sector = TWO_PI - gaps.max(axis=-1)  # the smallest arc holding every fish
    assert sector.max() <= np.radians(60) + 0.05  # offsets d_i move a fish's angle a little


def test_a_fraction_outside_0_1_is_refused_by_name():
    with pytest.raises(ShoalError, match=r"unordered_start_fraction must be a fraction in \[0, 1\], got 1.5"):
        TaskConfig(unordered_start_fraction=1.5)
