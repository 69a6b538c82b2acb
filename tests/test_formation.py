"""Formations: presets, expected distances as chords, ring neighbours, and bad slot lists."""

import numpy as np
import pytest

from simhub import Formation, ShoalError
from simhub.formation import ring_neighbours, slots_from_arcs


@pytest.mark.parametrize(
    ("preset", "sides"),
    [
        ("equilateral", [np.sqrt(3)] * 3),
        ("isosceles_right", [np.sqrt(2), np.sqrt(2), 2.0]),
        ("right_30_60", [1.0, np.sqrt(3), 2.0]),
    ],
)
def test_the_papers_triangles_have_the_right_sides(preset, sides):
    f = Formation.make(3, 70.0, preset)
    d = f.expected_distances_cm()
    got = sorted([d[0, 1], d[1, 2], d[0, 2]])
    np.testing.assert_allclose(got, 70.0 * np.array(sorted(sides)))


def test_equal_spacing_for_ten_fish_is_a_regular_decagon():
    d = Formation.make(10, 80.0).expected_distances_cm()
    np.testing.assert_allclose(np.diag(d, 1), 2 * 80 * np.sin(np.pi / 10))
    assert np.allclose(d, d.T) and np.all(np.diag(d) == 0)


def test_ring_neighbours_are_the_slots_ahead_and_behind():
    slots = np.array([0.0, 4.0, 1.0, 2.5])  # ccw order: 0, 2, 3, 1
    nb = ring_neighbours(slots, direction=1)
    assert nb[0].tolist() == [2, 1] and nb[1].tolist() == [0, 3]
    assert ring_neighbours(slots, direction=-1)[0].tolist() == [1, 2]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_fish": 3, "radius_cm": 0.0}, "radius_cm must be a finite number > 0, got 0.0"),
        ({"n_fish": 1, "radius_cm": 80.0}, "number of fish must be an integer >= 2, got 1"),
        ({"n_fish": 3, "radius_cm": 80.0, "slots": [0.0, 1.0]}, "one angle per fish \\(3\\), got 2"),
        ({"n_fish": 4, "radius_cm": 80.0, "slots": "equilateral"}, "needs 3 fish, got 4"),
        ({"n_fish": 3, "radius_cm": 80.0, "slots": "hexagon"}, "preset must be one of"),
        ({"n_fish": 2, "radius_cm": 80.0, "slots": [1.0, 1.0]}, "distinct"),
        ({"n_fish": 2, "radius_cm": 80.0, "slots": [0.0, float("nan")]}, "must be finite"),
    ],
)
def test_bad_formations_are_refused_naming_the_value(kwargs, message):
    with pytest.raises(ShoalError, match=message):
        Formation.make(**kwargs)


def test_arcs_must_close_the_circle():
    with pytest.raises(ShoalError, match="sum to 2\\*pi"):
        slots_from_arcs([1.0, 1.0])
