"""The classical controller holds the formation within the bounds measured in docs/benchmarks.md."""

import numpy as np
import pytest

from agents import ClassicalController, load_policy
from simhub import ModelConfig, ShoalError, TaskConfig, run_episode


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_four_fish_on_r80_for_1500_steps_hold_the_bound(seed):
    rows = run_episode(ClassicalController(), 4, 1500, seed=seed, radius_cm=80.0).rows()
    steady = rows[1]
    assert steady["window"] == "steady"
    # Issue target: steady err_t_rms < 5 cm, err_f_rms < 10 cm (measured ~2.2 / ~2.0, docs/benchmarks.md).
    assert steady["err_t_rms"] < 5.0 and steady["err_f_rms"] < 10.0
    assert steady["collisions"] == 0


@pytest.mark.parametrize(
    ("n_fish", "options"),
    [
        (3, {"slots": "right_30_60"}),
        (10, {}),
        (4, {"task": TaskConfig(direction="cw")}),
        (4, {"model": ModelConfig(dynamics="cpg")}),
        (4, {"task": TaskConfig(neighbours="ring")}),
    ],
)
def test_it_also_holds_other_formations_directions_and_dynamics(n_fish, options):
    rows = run_episode(ClassicalController(), n_fish, 1000, seed=4, radius_cm=80.0, **options).rows()
    assert rows[1]["err_t_rms"] < 5.0 and rows[1]["err_f_rms"] < 10.0


def test_without_control_the_formation_is_not_held():
    class Straight:
        name = "straight"
        takes_fish_ids = False

        def reset(self):
            pass

        def act(self, obs):
            return np.full(obs.shape[:-1], 7)

    rows = run_episode(Straight(), 4, 600, seed=0, radius_cm=80.0).rows()
    assert rows[1]["err_t_rms"] > 20.0


def test_act_is_a_pure_function_of_the_observation():
    obs = np.random.default_rng(0).normal(size=(6, 11))
    c = ClassicalController()
    assert np.array_equal(c.act(obs), c.act(obs.copy()))
    assert c.act(obs).shape == (6,) and set(c.act(obs).tolist()) <= set(range(15))


def test_unknown_policy_names_are_refused():
    assert load_policy("classical").name == "classical"
    message = "policy must be one of classical, default, mixed, explore or a policy file, got 'c3vdn'"
    with pytest.raises(ShoalError, match=message):
        load_policy("c3vdn")


def test_the_band_level_replaces_the_middle_speed_inside_the_band_and_nothing_else():
    from simhub import Pool
    from simhub.actions import TURNS

    law, high = ClassicalController(), ClassicalController(band_speed_level=2)
    obs = Pool(10, n_envs=32, seed=5).reset()
    inside = np.abs(law.spacing_error_cm(obs)) <= law.spacing_band_cm
    assert inside.any() and (~inside).any()
    a, b = law.act(obs), high.act(obs)
    assert np.array_equal(a[~inside], b[~inside])
    assert (a[inside] // len(TURNS) == 1).all() and (b[inside] // len(TURNS) == 2).all()
    with pytest.raises(ShoalError, match="band_speed_level must be 0, 1 or 2"):
        ClassicalController(band_speed_level=3)
