"""err_t, err_f exactly as the paper's formulas, the ROW shape, near-collisions."""

import numpy as np

from simhub import Formation
from simhub.metrics import error_row, near_pairs, step_errors


def test_step_errors_on_a_hand_computed_scene():
    formation = Formation.make(3, 50.0)
    centre = np.asarray(formation.centre_cm)
    slot_xy = formation.slot_positions_cm()
    xy = slot_xy.copy()
    xy[0] = centre + (slot_xy[0] - centre) * 1.1  # fish 0 is 5 cm outside its circle
    err = step_errors(xy[None], centre[None], np.array([50.0]), formation.expected_distances_cm()[None])
    np.testing.assert_allclose(err.tracking_sq_cm2[0], [25.0, 0.0, 0.0], atol=1e-9)
    d01 = np.hypot(*(xy[0] - xy[1]))
    gap = d01 - 50.0 * np.sqrt(3)
    np.testing.assert_allclose(err.formation_sq_cm2[0], [2 * gap**2, gap**2, gap**2], atol=1e-9)


def test_error_row_is_the_papers_formula_and_its_root():
    tracking = np.array([[1.0, 4.0], [9.0, 16.0]])  # T = 2, N = 2
    formation = np.array([[2.0, 2.0], [8.0, 8.0]])  # each already summed over the 2 neighbours
    row = error_row(2, "full", tracking, formation, collisions=3)
    assert row == {
        "fish": 2,
        "window": "full",
        "err_t": 7.5,
        "err_f": 20.0 / 8.0,
        "err_t_rms": np.sqrt(7.5),
        "err_f_rms": np.sqrt(2.5),
        "collisions": 3,
    }


def test_near_pairs_are_closer_than_a_body_width():
    xy = np.array([[[0.0, 0.0], [9.0, 0.0], [30.0, 0.0]]])
    d = np.hypot(*(xy[:, :, None] - xy[:, None, :]).transpose(3, 0, 1, 2))
    assert near_pairs(d, 10.0)[0].tolist() == [True, False, False]
