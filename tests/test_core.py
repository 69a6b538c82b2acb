"""The batched pool: determinism, batched equals single, the motion and noise models, walls, bad input."""

from dataclasses import replace

import numpy as np
import pytest

from agents import ClassicalController
from simhub import Formation, ModelConfig, Pool, ShoalError, TaskConfig, action_index
from simhub.actions import DELTA_ALPHA_TABLE_RAD, DELTA_P_CM, STOP, heading_change_rad
from simhub.observation import reward

POLICY = ClassicalController()


def _roll(pool: Pool, steps: int) -> list[np.ndarray]:
    out = [pool.reset().copy()]
    for _ in range(steps):
        a = POLICY.act(pool.obs.reshape(-1, 11)).reshape(pool.n_envs, pool.n_fish)
        out.append(pool.step(a).obs.copy())
        out.append(pool.xy_cm.copy())
    return out


def test_same_seed_same_bytes_and_another_seed_differs():
    a = _roll(Pool(4, n_envs=3, seed=7), 60)
    b = _roll(Pool(4, n_envs=3, seed=7), 60)
    c = _roll(Pool(4, n_envs=3, seed=8), 60)
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))
    assert a[-1].tobytes() != c[-1].tobytes()


@pytest.mark.parametrize("dynamics", ["table", "cpg"])
def test_environment_b_of_a_batch_equals_a_single_pool_seeded_seed_plus_b(dynamics):
    model = ModelConfig(dynamics=dynamics)
    batch = _roll(Pool(3, n_envs=5, seed=100, model=model), 80)
    for b in range(5):
        single = _roll(Pool(3, n_envs=1, seed=100 + b, model=model), 80)
        for x, y in zip(batch, single, strict=True):
            assert x[b].tobytes() == y[0].tobytes()


def test_a_fish_keeps_its_noise_when_other_fish_join():
    formation3 = Formation.make(3, 80.0)
    formation4 = Formation.make(4, 80.0)
    p3 = Pool(3, seed=5, formation=formation3, fish_ids=[10, 11, 12])
    p4 = Pool(4, seed=5, formation=formation4, fish_ids=[10, 11, 12, 13])
    xy = np.array([[[100.0, 100.0], [150.0, 60.0], [200.0, 100.0], [150.0, 150.0]]])
    p3.set_poses(xy[:, :3], np.zeros((1, 3)))
    p4.set_poses(xy, np.zeros((1, 4)))
    np.testing.assert_array_equal(p3.observed_xy_cm[0], p4.observed_xy_cm[0, :3])


def test_noiseless_table_motion_matches_table_i_and_left_is_counter_clockwise():
    model = ModelConfig(walls="none").noiseless()
    pool = Pool(2, formation=Formation.make(2, 80.0), model=model)
    pool.set_poses(np.array([[[100.0, 100.0], [200.0, 100.0]]]), np.zeros((1, 2)))
    left, straight = action_index("middle", "gradual_left"), action_index("high", "straight")
    pool.step(np.array([[left, straight]]))
    dpsi = heading_change_rad(DELTA_ALPHA_TABLE_RAD[left])
    assert dpsi > 0 and pool.heading_rad[0, 0] == pytest.approx(dpsi)
    step = pool.xy_cm[0] - np.array([[100.0, 100.0], [200.0, 100.0]])
    np.testing.assert_allclose(np.hypot(*step.T), [DELTA_P_CM[left], DELTA_P_CM[straight]])
    assert step[0, 1] > 0  # a left turn drifts to +y when heading +x


def test_cpg_dynamics_reach_table_speed_through_the_zeta_r_transient():
    model = ModelConfig(dynamics="cpg", walls="none").noiseless()
    pool = Pool(2, formation=Formation.make(2, 80.0), model=model)
    pool.set_poses(np.array([[[100.0, 100.0], [200.0, 100.0]]]), np.zeros((1, 2)))
    fast = action_index("high", "straight")
    speeds = []
    for _ in range(20):
        before = pool.xy_cm.copy()
        pool.step(np.full((1, 2), fast))
        speeds.append(np.hypot(*(pool.xy_cm - before)[0, 0]))
    assert speeds[0] < 0.5 * DELTA_P_CM[fast]
    assert np.all(np.diff(speeds) > 0)
    assert speeds[-1] == pytest.approx(DELTA_P_CM[fast], rel=1e-3)


def test_observation_error_has_the_papers_magnitude_and_a_uniform_direction():
    pool = Pool(3, n_envs=2000, seed=3)
    pool.reset()
    error = (pool.observed_xy_cm - pool.xy_cm).reshape(-1, 2)
    magnitude = np.hypot(*error.T)
    assert magnitude.mean() == pytest.approx(4.0, abs=0.03)
    assert magnitude.std() == pytest.approx(0.5, abs=0.03)
    assert np.abs(error.mean(axis=0)).max() < 0.15


def test_motion_error_has_the_papers_magnitude():
    model = replace(ModelConfig(walls="none"), obs_noise_mean_cm=0.0, obs_noise_std_cm=0.0)
    pool = Pool(3, n_envs=2000, seed=3, model=model, formation=Formation.make(3, 80.0))
    pool.reset()
    before = pool.xy_cm.copy()
    heading = pool.heading_rad.copy()
    stop = action_index("low", "straight")
    pool.step(np.full((2000, 3), stop))
    expected = before + DELTA_P_CM[stop] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    magnitude = np.hypot(*(pool.xy_cm - expected).reshape(-1, 2).T)
    assert magnitude.mean() == pytest.approx(0.5, abs=0.01)
    assert magnitude.std() == pytest.approx(0.1, abs=0.01)


def test_episode_start_follows_the_paper():
    task = TaskConfig()
    pool = Pool(3, n_envs=500, seed=1, model=ModelConfig(walls="none"), task=task)
    pool.reset()
    assert 60 <= pool.radius_cm.min() and pool.radius_cm.max() <= 90
    true = pool.true_observation()
    assert np.abs(true[..., 2]).max() <= 20 + 1e-9
    assert np.abs(true[..., 0]).max() <= 0.2 * np.pi + 1e-9
    assert pool.step_count.max() == 0


def test_walls_keep_fish_in_the_pool():
    pool = Pool(2, formation=Formation.make(2, 80.0), model=ModelConfig().noiseless())
    pool.set_poses(np.array([[[299.5, 100.0], [150.0, 0.2]]]), np.array([[0.0, -np.pi / 2]]))
    for _ in range(10):
        pool.step(np.full((1, 2), action_index("high", "straight")))
    assert pool.xy_cm[0, 0, 0] == 300.0 and pool.xy_cm[0, 1, 1] == 0.0


def test_reward_is_the_papers_formula_on_the_observation():
    obs = np.zeros(11)
    obs[2], obs[3], obs[4], obs[9], obs[10] = -3.0, 50.0, 70.0, 55.0, 60.0
    assert reward(obs) == -3.0 - 5.0 - 10.0


def test_the_crowding_term_charges_only_a_neighbour_closer_than_both_thresholds():
    from simhub.observation import reward_of_planes

    obs = np.zeros(11)
    obs[2], obs[3], obs[4], obs[9], obs[10] = 0.0, 8.0, 30.0, 18.0, 12.0
    paper = reward_of_planes(obs, 1.0)
    assert paper == -10.0 - 18.0
    # j is 8 cm away: under min(14, 18) by 6; k is 30 cm away: not crowding although its target is 12
    assert reward_of_planes(obs, 1.0, proximity_weight=4.0, proximity_cm=14.0) == paper - 4.0 * 6.0
    obs[3] = 11.0  # under 14 but its target 10.5 is closer still: the formation asks for it, no charge
    obs[9] = 10.5
    assert reward_of_planes(obs, 1.0, 4.0, 14.0) == reward_of_planes(obs, 1.0)


def test_the_huber_gap_term_is_square_within_delta_and_the_papers_beyond():
    from simhub.observation import reward_of_planes

    obs = np.zeros(11)
    obs[3], obs[4], obs[9], obs[10] = 51.0, 40.0, 50.0, 50.0  # gap errors 1 (within 3) and 10 (beyond)
    assert reward_of_planes(obs, 1.0) == -11.0
    assert reward_of_planes(obs, 1.0, gap_huber_cm=3.0) == pytest.approx(-(1.0 / 6.0) - (10.0 - 1.5))
    with pytest.raises(ShoalError, match="gap_huber_cm must be"):
        TaskConfig(gap_huber_cm=-1.0)


def test_the_dead_band_gap_term_charges_nothing_within_the_band_and_the_excess_beyond():
    from simhub.observation import reward_of_planes

    obs = np.zeros(11)
    obs[3], obs[4], obs[9], obs[10] = 52.0, 40.0, 50.0, 50.0  # gap errors 2 (within 3) and 10 (beyond)
    assert reward_of_planes(obs, 1.0, gap_dead_band_cm=3.0) == pytest.approx(-7.0)
    assert reward_of_planes(obs, 1.0, gap_huber_cm=2.0, gap_dead_band_cm=3.0) == pytest.approx(-6.0)
    with pytest.raises(ShoalError, match="gap_dead_band_cm must be"):
        TaskConfig(gap_dead_band_cm=-0.5)


def _first_step_rewards(tasks: list[TaskConfig], actions=None, xy_cm=None) -> list[np.ndarray]:
    """The first step's rewards of a 3-fish pool on R_C = 80 (seed 0) under each task: the same start, the same
    actions (straight at the low level unless given), the fish put at xy_cm (1, 3, 2) if given."""
    actions = np.zeros((1, 3), np.int64) if actions is None else actions
    rewards = []
    for task in tasks:
        pool = Pool(3, seed=0, formation=Formation.make(3, 80.0), task=task)
        pool.reset()
        if xy_cm is not None:
            pool.set_poses(np.asarray(xy_cm), np.zeros((1, 3)))
        rewards.append(pool.step(actions).reward)
    return rewards


def test_the_pool_pays_the_crowding_term_its_task_names():
    tasks = [TaskConfig(proximity_weight=weight, reward_from="true") for weight in (0.0, 5.0)]
    rewards = _first_step_rewards(tasks, xy_cm=[[[150.0, 20.0], [156.0, 20.0], [150.0, 180.0]]])
    assert (rewards[1][0, :2] < rewards[0][0, :2] - 1.0).all()  # the two close fish pay
    assert rewards[1][0, 2] == rewards[0][0, 2]  # the far one does not


def test_the_pool_pays_the_dead_band_its_task_names():
    rewards = _first_step_rewards([TaskConfig(gap_dead_band_cm=band, reward_from="true") for band in (0.0, 4.0)])
    # each fish has two gaps: the band takes up to 4 cm off each, never more, and never makes a reward worse
    gain = rewards[1] - rewards[0]
    assert (gain > 0.0).all() and (gain <= 8.0 + 1e-9).all()


def test_the_effort_term_charges_the_low_and_high_speeds_alike_and_nothing_else():
    formation = Formation.make(3, 80.0)
    actions = np.array([[2, 7, 12]], np.int64)  # straight at the low, middle and high speed
    rewards = _first_step_rewards([TaskConfig(effort_weight=weight) for weight in (0.0, 1.5)], actions)
    np.testing.assert_array_equal(rewards[0] - rewards[1], [[1.5, 0.0, 1.5]])
    pool = Pool(3, seed=0, formation=formation, task=TaskConfig(effort_weight=1.5))
    pool.reset()
    stopped = pool.step(np.array([[STOP, STOP, STOP]], np.int64)).reward
    pool = Pool(3, seed=0, formation=formation)
    pool.reset()
    np.testing.assert_array_equal(stopped, pool.step(np.array([[STOP, STOP, STOP]], np.int64)).reward)


def test_a_new_formation_takes_effect_at_once():
    pool = Pool(3, seed=0, formation=Formation.make(3, 80.0))
    pool.reset()
    pool.set_formation(Formation.make(3, 60.0, "isosceles_right"))
    np.testing.assert_allclose(sorted(pool.expected_cm[0][np.triu_indices(3, 1)]), [60 * 2**0.5] * 2 + [120.0])
    assert pool.formation().radius_cm == 60.0


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda p: p.step(np.array([[0, 15, 1]])), "action index must be an integer 0..14, got 15"),
        (lambda p: p.step(np.array([[0, 1]])), "actions must have shape \\(1, 3\\)"),
        (lambda p: p.set_poses(np.full((1, 3, 2), np.nan), np.zeros((1, 3))), "xy_cm must be finite, got nan"),
        (lambda p: p.set_poses(np.zeros((1, 3, 2)), np.array([[0, np.inf, 0]])), "heading_rad must be finite"),
        (lambda p: p.set_formation(Formation.make(4, 80.0)), "formation has 4 slots but the pool has 3 fish"),
    ],
)
def test_bad_input_raises_a_clear_error_and_changes_nothing(call, message):
    pool = Pool(3, seed=0, formation=Formation.make(3, 80.0))
    pool.reset()
    before = (pool.xy_cm.copy(), pool.heading_rad.copy(), pool.obs.copy(), pool.step_count.copy())
    with pytest.raises(ShoalError, match=message):
        call(pool)
    after = (pool.xy_cm, pool.heading_rad, pool.obs, pool.step_count)
    assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_fish": 1}, "number of fish must be an integer >= 2, got 1"),
        ({"n_fish": 3, "n_envs": 0}, "n_envs must be an integer >= 1, got 0"),
        ({"n_fish": 3, "slots": [0.0, 1.0]}, "one angle per fish"),
        ({"n_fish": 3, "fish_ids": [1, 1, 2]}, "fish_ids must be 3 distinct integers"),
    ],
)
def test_bad_pool_parameters_are_refused(kwargs, message):
    with pytest.raises(ShoalError, match=message):
        Pool(**kwargs)


def test_bad_model_and_task_parameters_are_refused():
    with pytest.raises(
        ShoalError, match="dynamics must be table, cpg, reference, reference-b or learned:MODEL, got .euler."
    ):
        ModelConfig(dynamics="euler")
    with pytest.raises(ShoalError, match="obs_noise_mean_cm must be a finite number >= 0, got -1"):
        ModelConfig(obs_noise_mean_cm=-1)
    with pytest.raises(ShoalError, match="perceptual_radius_cm must be a finite number > 0, got -1"):
        TaskConfig(perceptual_radius_cm=-1)
    with pytest.raises(ShoalError, match="direction must be one of ccw, cw, got 'up'"):
        TaskConfig(direction="up")
    with pytest.raises(ShoalError, match="proximity_weight must be a finite number >= 0, got -2"):
        TaskConfig(proximity_weight=-2)
    with pytest.raises(ShoalError, match="effort_weight must be a finite number >= 0, got -1"):
        TaskConfig(effort_weight=-1)


def test_step_before_reset_is_refused():
    with pytest.raises(ShoalError, match="step\\(\\) before reset\\(\\)"):
        Pool(3).step(np.zeros((1, 3), dtype=int))


def test_motion_error_along_the_heading_is_a_speed_error():
    model = replace(ModelConfig(walls="none", motion_noise_direction="along_heading"), motion_heading_noise_std_rad=0.0)
    pool = Pool(3, n_envs=500, seed=4, model=model, formation=Formation.make(3, 80.0))
    pool.reset()
    before, heading = pool.xy_cm.copy(), pool.heading_rad.copy()
    straight = action_index("middle", "straight")
    pool.step(np.full((500, 3), straight))
    error = pool.xy_cm - before - DELTA_P_CM[straight] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    sideways = -error[..., 0] * np.sin(heading) + error[..., 1] * np.cos(heading)
    forward = error[..., 0] * np.cos(heading) + error[..., 1] * np.sin(heading)
    assert np.abs(sideways).max() < 1e-9
    assert np.abs(forward).mean() == pytest.approx(0.5, abs=0.01) and abs(forward.mean()) < 0.05
