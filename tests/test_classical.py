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
