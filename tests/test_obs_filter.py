"""The on-board observation filter: less noise, angle-safe, restarts a neighbour's fields when it changes."""

import numpy as np
import pytest

from agents.obs_filter import ObservationFilter
from simhub import ShoalError


def test_smoothing_cuts_the_noise_of_a_still_scene():
    rng = np.random.default_rng(0)
    truth = np.array([0.1, 0.2, 5.0, 100.0, 120.0, 0.0, 0.1, 1.0, -1.0, 100.0, 120.0])
    f = ObservationFilter(0.3)
    raw_err, filt_err = [], []
    for _ in range(500):
        noisy = truth + rng.normal(0, [0.05, 0.05, 3, 3, 3, 0.05, 0.05, 0.05, 0.05, 0, 0])
        out = f(noisy[None])[0]
        raw_err.append(noisy - truth)
        filt_err.append(out - truth)
    raw, filt = np.std(raw_err[50:], axis=0), np.std(filt_err[50:], axis=0)
    assert np.all(filt[:9] < 0.6 * raw[:9])
    assert np.array_equal(np.array(filt_err)[:, 9:], np.zeros((500, 2)))  # d_hat passes through


def test_angles_are_smoothed_across_the_pi_seam():
    f = ObservationFilter(0.5)
    obs = np.zeros((1, 11))
    obs[0, 7] = np.pi - 0.1
    f(obs)
    obs[0, 7] = -np.pi + 0.1
    out = f(obs)
    assert abs(abs(out[0, 7]) - np.pi) < 1e-9  # halfway along the short arc, not through 0


def test_a_new_neighbour_restarts_its_fields():
    f = ObservationFilter(0.2)
    obs = np.zeros((1, 11))
    obs[0, [3, 4]] = [50.0, 80.0]
    f(obs)
    obs[0, [3, 4, 7]] = [120.0, 81.0, 2.0]  # neighbour j is another fish now; k moved 1 cm
    out = f(obs)
    assert out[0, 3] == 120.0 and out[0, 7] == 2.0
    assert out[0, 4] == pytest.approx(80.2)


def test_bad_smoothing_is_refused():
    with pytest.raises(ShoalError, match="smoothing must be in \\(0, 1\\], got 0"):
        ObservationFilter(0)
