"""Geometry and the observation: wrapping, signed distance, known scenes, and rigid-motion invariance."""

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from simhub.geometry import signed_distance_to_circle, wrap_angle
from simhub.observation import OBS_FIELDS, observe, pairwise_distances

finite_angle = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)


@given(finite_angle)
def test_wrap_angle_lands_in_range_and_keeps_the_direction(a):
    w = float(wrap_angle(a))
    assert -np.pi - 1e-12 <= w <= np.pi + 1e-12
    assert np.isclose(np.cos(w), np.cos(a), atol=1e-9) and np.isclose(np.sin(w), np.sin(a), atol=1e-9)


@given(
    st.floats(min_value=1.0, max_value=200.0),
    st.floats(min_value=-0.99, max_value=5.0),
    st.floats(min_value=0.0, max_value=2 * np.pi),
)
def test_signed_distance_is_positive_inside_and_negative_outside(radius, fraction, angle):
    rho = radius * (1.0 - fraction) if fraction <= 1 else radius * fraction
    point = np.array([10.0 + rho * np.cos(angle), -3.0 + rho * np.sin(angle)])
    d = float(signed_distance_to_circle(point, np.array([10.0, -3.0]), radius))
    assert np.isclose(d, radius - rho, atol=1e-9)
    assert (d > 0) == (rho < radius) or np.isclose(rho, radius)


def _scene(xy, heading, centre, radius, slots):
    slots = np.asarray(slots)
    expected = 2 * radius * np.abs(np.sin(0.5 * (slots[:, None] - slots[None, :])))
    return xy[None], heading[None], centre[None], np.array([radius]), expected[None]


def test_fish_on_the_circle_along_the_tangent_sees_the_chord_to_its_traction_point():
    radius, r_e = 80.0, 40.0
    theta = 0.3 + 2 * np.pi / 3 * np.arange(3)
    centre = np.array([150.0, 100.0])
    xy = centre + radius * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    for direction in (1, -1):
        heading = theta + direction * np.pi / 2
        values, _ = observe(*_scene(xy, heading, centre, radius, theta), r_e, direction)
        delta = np.arccos(1 - r_e**2 / (2 * radius**2))
        np.testing.assert_allclose(values[0, :, 0], 0.0, atol=1e-12)  # alpha_i
        np.testing.assert_allclose(values[0, :, 1], direction * delta / 2, atol=1e-12)  # beta_i
        np.testing.assert_allclose(values[0, :, 2], 0.0, atol=1e-9)  # d_i
        np.testing.assert_allclose(values[0, :, 9:11], radius * np.sqrt(3), atol=1e-9)


def test_d_i_is_positive_inside_and_beta_points_at_the_circle_when_it_is_out_of_reach():
    centre, radius = np.array([0.0, 0.0]), 80.0
    xy = np.array([[10.0, 0.0], [150.0, 0.0], [0.0, 79.0]])
    heading = np.array([np.pi / 2, np.pi / 2, np.pi])
    values, _ = observe(*_scene(xy, heading, centre, radius, [0.0, 2.0, 4.0]), 40.0, 1)
    assert values[0, 0, 2] == 70.0 and values[0, 1, 2] == -70.0 and values[0, 2, 2] == 1.0
    # Fish 0 is 70 cm inside (beyond R_E = 40): q is the projection, straight to its right (-x side is behind).
    np.testing.assert_allclose(values[0, 0, 1], -np.pi / 2, atol=1e-12)
    # Fish 1 is 70 cm outside heading +y: the projection lies at -x from it, i.e. to its left.
    np.testing.assert_allclose(values[0, 1, 1], np.pi / 2, atol=1e-12)


def test_the_two_nearest_fish_are_the_neighbours_closest_first():
    xy = np.array([[0.0, 0.0], [50.0, 0.0], [0.0, 10.0], [0.0, -30.0], [300.0, 0.0]])
    values, nb = observe(*_scene(xy, np.zeros(5), np.array([0.0, 0.0]), 80.0, np.arange(5)), 40.0, 1)
    assert nb[0, 0].tolist() == [2, 3]
    assert values[0, 0, OBS_FIELDS.index("d_ij")] == 10.0 and values[0, 0, OBS_FIELDS.index("d_ik")] == 30.0
    np.testing.assert_allclose(values[0, 0, OBS_FIELDS.index("phi_ij")], np.pi / 2)
    np.testing.assert_allclose(values[0, 0, OBS_FIELDS.index("phi_ik")], -np.pi / 2)


coordinate = st.floats(min_value=-150.0, max_value=150.0, allow_nan=False)


@given(
    xy=st.lists(st.tuples(coordinate, coordinate), min_size=3, max_size=6),
    headings=st.lists(st.floats(min_value=-np.pi, max_value=np.pi), min_size=6, max_size=6),
    centre=st.tuples(coordinate, coordinate),
    radius=st.floats(min_value=30.0, max_value=120.0),
    rotation=st.floats(min_value=-np.pi, max_value=np.pi),
    shift=st.tuples(coordinate, coordinate),
    direction=st.sampled_from([1, -1]),
)
def test_observation_is_invariant_under_rotating_and_translating_the_whole_scene(
    xy, headings, centre, radius, rotation, shift, direction
):
    xy = np.array(xy)
    n = len(xy)
    heading = np.array(headings[:n])
    centre = np.array(centre)
    r_e = 40.0
    d = pairwise_distances(xy[None])[0] + np.diag(np.full(n, np.inf))
    sorted_d = np.sort(d, axis=1)
    assume(np.all(np.diff(sorted_d[:, :3], axis=1) > 1e-6))  # no ties among the nearest
    assume(sorted_d[:, 0].min() > 1e-3)  # no two fish on the same spot (bearing undefined)
    rho = np.hypot(*(xy - centre).T)
    assume(np.all(rho > 1e-3))
    cos_delta = (rho**2 + radius**2 - r_e**2) / (2 * rho * radius)
    assume(np.all(np.abs(np.abs(cos_delta) - 1.0) > 1e-6))  # away from the reach boundary
    slots = np.linspace(0, 2 * np.pi, n, endpoint=False)

    rot = np.array([[np.cos(rotation), -np.sin(rotation)], [np.sin(rotation), np.cos(rotation)]])
    moved_xy = xy @ rot.T + np.array(shift)
    moved_centre = centre @ rot.T + np.array(shift)
    a, nb_a = observe(*_scene(xy, heading, centre, radius, slots), r_e, direction)
    b, nb_b = observe(*_scene(moved_xy, heading + rotation, moved_centre, radius, slots), r_e, direction)
    assert np.array_equal(nb_a, nb_b)
    angle_cols = [OBS_FIELDS.index(f) for f in ("alpha_i", "beta_i", "alpha_ij", "alpha_ik", "phi_ij", "phi_ik")]
    dist_cols = [i for i in range(11) if i not in angle_cols]
    np.testing.assert_allclose(wrap_angle(a[..., angle_cols] - b[..., angle_cols]), 0.0, atol=1e-6)
    np.testing.assert_allclose(a[..., dist_cols], b[..., dist_cols], atol=1e-6)
