"""The hot paths (issue 15): the lean B = 1 step and the one-fish policy compute what they computed before."""

import math
from dataclasses import replace

import numpy as np
import pytest

from agents import load_policy
from agents.features import N_FEATURES, features, features_one
from agents.policy_file import _one_fish_network
from simhub import Formation, ModelConfig, Pool, TaskConfig
from simhub.errors import ShoalError
from simhub.observation import FormationObserver, nearest_neighbours, observe, pairwise_distances, reward

POLICY = load_policy("default")


def _roll(pool: Pool, actions: np.ndarray) -> list[np.ndarray]:
    """Everything a step leaves behind, over the steps of `actions` (T, B, N) (and the episode ends in them)."""
    out = [pool.reset().copy()]
    for a in actions:
        r = pool.step(np.ascontiguousarray(a))
        out += [r.obs.copy(), r.reward.copy(), pool.xy_cm.copy(), pool.heading_rad.copy(), pool.neighbours.copy()]
        out += [pool.observed_xy_cm.copy(), pool.observed_heading_rad.copy(), pool.motion_state.copy()]
        if r.truncated.all():
            out.append(pool.reset().copy())
    return out


@pytest.mark.parametrize(
    "model",
    [ModelConfig(), ModelConfig(dynamics="cpg", motion_noise_direction="along_heading"), ModelConfig(walls="none")],
    ids=["table", "cpg-along", "open-water"],
)
def test_a_single_pool_drawing_noise_many_steps_ahead_equals_its_environment_of_a_batch(model):
    # 300 steps cross the single pool's blocks of step noise (128 steps at N = 3) and two episode ends.
    task = TaskConfig(episode_steps=120, reward_from="true")
    actions = np.random.default_rng(1).integers(-1, 15, (300, 4, 3))  # with safe stops
    batch = _roll(Pool(3, n_envs=4, seed=50, model=model, task=task), actions)
    for b in range(4):
        single = _roll(Pool(3, n_envs=1, seed=50 + b, model=model, task=task), actions[:, b : b + 1])
        for x, y in zip(batch, single, strict=True):
            assert x[b].tobytes() == y[0].tobytes()


def test_a_pool_put_at_another_step_draws_that_steps_noise():
    formation = Formation.make(3, 80.0)
    a, b = Pool(3, seed=9, formation=formation), Pool(3, seed=9, formation=formation)
    a.reset()
    b.reset()
    actions = np.random.default_rng(2).integers(0, 15, (200, 1, 3))
    for k in range(150):
        a.step(actions[k])
    # As the hub seeks a recording: the step counter moved from outside, then the poses set.
    b.step_count[:] = a.step_count
    b.motion_state[:] = a.motion_state
    b.set_poses(a.xy_cm, a.heading_rad)
    assert b.obs.tobytes() == a.obs.tobytes()
    for k in range(150, 200):
        assert b.step(actions[k]).obs.tobytes() == a.step(actions[k]).obs.tobytes()
    assert b.xy_cm.tobytes() == a.xy_cm.tobytes()


def test_the_observation_of_planes_is_the_observation_of_poses():
    rng = np.random.default_rng(3)
    task = TaskConfig(direction="cw", perceptual_radius_cm=120.0)
    for n_envs, n_fish in ((1, 2), (1, 3), (2, 4), (3, 10)):
        xy = rng.uniform(0, 200, (n_envs, n_fish, 2))
        heading = rng.uniform(-4, 4, (n_envs, n_fish))
        observer = FormationObserver.of(
            rng.uniform(100, 200, (n_envs, 2)), rng.uniform(30, 90, n_envs), rng.uniform(0, 6, (n_envs, n_fish)), task
        )
        values, nb = observer.observe(xy, heading)
        planes, pairs = observer.observe_planes(np.concatenate([xy.transpose(2, 0, 1), heading[None]]))
        assert planes.transpose(1, 2, 0).tobytes() == values.tobytes()
        assert np.array_equal(pairs.transpose(1, 2, 0), nb)
        free = observe(xy, heading, observer.centre_cm, observer.radius_cm, observer.expected_cm, 120.0, -1)
        assert free.values.tobytes() == values.tobytes()
        gaps = np.abs(values[..., 3] - values[..., 9]), np.abs(values[..., 4] - values[..., 10])
        assert np.array_equal(reward(values, 3.0), -3.0 * np.abs(values[..., 2]) - gaps[0] - gaps[1])


@pytest.mark.parametrize("n_fish", [2, 3, 4, 7])
def test_the_nearest_neighbours_are_the_stable_sorts_first_two(n_fish):
    rng = np.random.default_rng(n_fish)
    xy = np.round(rng.uniform(0, 20, (50, n_fish, 2)))  # on a grid: many ties
    d = pairwise_distances(xy)
    expected = d.copy()
    expected[:, np.arange(n_fish), np.arange(n_fish)] = np.inf
    expected = np.argsort(expected, axis=-1, kind="stable")[..., :2]
    if n_fish == 2:
        expected[:, :, 1] = expected[:, :, 0]
    assert np.array_equal(nearest_neighbours(d), expected)


def _features_as_documented(obs: np.ndarray) -> np.ndarray:
    """agents.features' transform as its docstring writes it, one column at a time."""
    o = np.asarray(obs, dtype=np.float64)
    columns = [o[..., 0], o[..., 1], o[..., 2] / 10.0, (o[..., 3] - o[..., 9]) / 10.0, (o[..., 4] - o[..., 10]) / 10.0,
               o[..., 5], o[..., 6], np.cos(o[..., 7]), np.sin(o[..., 7]), np.cos(o[..., 8]), np.sin(o[..., 8]),
               o[..., 9] / 100.0, o[..., 10] / 100.0]  # fmt: skip
    return np.clip(np.stack(columns, axis=-1).astype(np.float32), -10.0, 10.0)


def test_features_are_the_documented_transform_bit_for_bit():
    rng = np.random.default_rng(4)
    for shape in ((1, 11), (3, 11), (64, 3, 11), (11,)):
        for scale in (1.0, 50.0, 1e4):
            obs = rng.normal(0, scale, shape)
            out = features(obs)
            assert out.dtype == np.float32 and out.shape == shape[:-1] + (N_FEATURES,)
            assert out.tobytes() == _features_as_documented(obs).tobytes()


def test_one_observations_features_in_plain_python_are_the_batched_features_bit_for_bit():
    rng = np.random.default_rng(5)
    for scale in (1.0, 50.0, 1e4):  # 1e4: every clip bound is met
        obs = rng.normal(0, scale, (4000, 11))
        one = np.concatenate([features_one(row) for row in obs.tolist()])
        assert one.dtype == np.float32 and one.shape == (4000, N_FEATURES)
        assert one.tobytes() == features(obs).tobytes()
    angles = rng.uniform(-np.pi, np.pi, 20000)  # features_one's cos and sin are the C library's: numpy's here
    assert np.array_equal(np.cos(angles), [math.cos(a) for a in angles])
    assert np.array_equal(np.sin(angles), [math.sin(a) for a in angles])


def _observations(n: int, seed: int) -> np.ndarray:
    """n observations: half from pools with the training task's varied starts, half uniform over their ranges."""
    task = TaskConfig(slot_sampling="random_arcs", pair_arcs_fraction=0.5, wide_start_fraction=0.3)
    pool = Pool(3, n_envs=64, seed=seed, task=task)
    obs, seen = pool.reset(), []
    rng = np.random.default_rng(seed)
    while sum(len(o) for o in seen) < n // 2:
        obs = pool.step(rng.integers(0, 15, (64, 3))).obs
        seen.append(obs.reshape(-1, 11))
    m = n - n // 2
    uniform = np.concatenate(
        [rng.uniform(-np.pi, np.pi, (m, 2)), rng.uniform(-80, 80, (m, 1)), rng.uniform(0, 180, (m, 2)),
         rng.uniform(-np.pi, np.pi, (m, 4)), rng.uniform(5, 180, (m, 2))], axis=1,
    )  # fmt: skip
    return np.concatenate([np.concatenate(seen)[: n // 2], uniform])


def test_one_fishs_greedy_action_is_the_argmax_of_the_mean_of_its_streams():
    assert POLICY.stream_rule == "mean"
    obs = _observations(6000, seed=7)
    exact = POLICY.q_values(obs)  # the streams one by one, then V + A - mean(A): the reference
    streams = POLICY._mean_of_streams(features(obs).astype(np.float64))
    assert np.array_equal(exact.argmax(-1), streams.argmax(-1))
    single = np.array([POLICY.act(obs[i : i + 1], fish_ids=[i % 3])[0] for i in range(len(obs))])
    assert np.array_equal(single, streams.argmax(-1))
    one = np.array([POLICY.act_one(row, i % 3) for i, row in enumerate(obs.tolist())])  # a fish process's call
    assert np.array_equal(one, streams.argmax(-1))
    for n in (3, 10):  # a group of fish in one call (up to FUSED_MAX_FISH)
        groups = np.concatenate([POLICY.act(obs[g : g + n]) for g in range(0, 100 * n, n)])
        assert np.array_equal(groups, streams[: 100 * n].argmax(-1))
    assert np.array_equal(POLICY.act(obs.reshape(-1, 3, 11)).reshape(-1), streams.argmax(-1))  # a batch beyond it


def test_a_fish_process_network_in_its_own_buffers_gives_the_fused_networks_bits():
    obs = _observations(2000, seed=11)
    (w, b), *hidden, (w_last, b_last) = POLICY._fused
    one_fish = _one_fish_network(POLICY._fused, POLICY.weights.n_streams)
    for row in obs.tolist():
        x = features_one(row)
        h = (x @ w + b).reshape(1, POLICY.weights.n_streams, -1)  # fresh arrays, as `_fused_greedy` makes them
        for wh, bh in hidden:
            h = np.vecmat(np.maximum(h, 0.0), wh) + bh
        q = np.maximum(h, 0.0).reshape(1, -1) @ w_last + b_last
        assert one_fish(x) == int(q.argmax())
        assert np.array_equal(one_fish.q, q)  # the same bits, not only the same argmax


def test_fish_processes_share_one_mapped_copy_of_the_weights_and_act_with_its_bits(tmp_path):
    private, shared, other = (load_policy("default") for _ in range(3))
    assert shared.share_weights(tmp_path) and other.share_weights(tmp_path)
    files = list(tmp_path.iterdir())
    assert len(files) == 1 and files[0].suffix == ".f64"  # the second process mapped the first one's file
    for row in _observations(1000, seed=13).tolist():
        assert shared.act_one(row, 0) == private.act_one(row, 0)
        assert np.array_equal(shared._one_fish.q, private._one_fish.q)  # the same bits
    files[0].write_bytes(b"\0" * files[0].stat().st_size)  # a file that does not hold the weights is written again
    again = load_policy("default")
    assert again.share_weights(tmp_path)
    row = _observations(4, seed=14).tolist()[0]
    assert again.act_one(row, 0) == private.act_one(row, 0) and np.array_equal(again._one_fish.q, private._one_fish.q)
    with pytest.raises(OSError):  # no folder there: run_agent logs it and acts on its own copy
        load_policy("default").share_weights(files[0] / "weights")
    mod = type(POLICY)(POLICY.weights, {**POLICY.meta, "stream_rule": "mod"})
    assert not mod.share_weights(tmp_path)  # its act_one goes through act: nothing of its own to share


def test_the_mean_of_streams_is_each_streams_network_averaged():
    obs = _observations(200, seed=8)
    x = features(obs).astype(np.float64)
    per_stream = []
    for s in range(POLICY.weights.n_streams):
        h = x
        for k, (w, b) in enumerate(POLICY.weights.streams):
            h = h @ w[s] + b[s]
            h = np.maximum(h, 0.0) if k < len(POLICY.weights.streams) - 1 else h
        per_stream.append(h)
    np.testing.assert_allclose(POLICY._mean_of_streams(x), np.mean(per_stream, axis=0), rtol=1e-12, atol=1e-12)


def test_a_policy_with_the_mod_rule_still_picks_each_fishs_stream():
    mod = type(POLICY)(POLICY.weights, {**POLICY.meta, "stream_rule": "mod"})
    obs = _observations(30, seed=9).reshape(10, 3, 11)
    q = mod.q_values(obs, fish_ids=[4, 5, 6])
    for i, fish in enumerate((4, 5, 6)):
        alone = mod.q_values(obs[:, i : i + 1], fish_ids=[fish])[:, 0]
        np.testing.assert_allclose(q[:, i], alone, atol=1e-12)
        assert [mod.act_one(o.tolist(), fish) for o in obs[:, i]] == q[:, i].argmax(-1).tolist()  # through act


def test_a_fish_process_with_an_on_board_filter_acts_through_it_and_a_short_observation_is_refused():
    filtered = type(POLICY)(POLICY.weights, {**POLICY.meta, "obs_smoothing": 0.5})
    twin = type(POLICY)(POLICY.weights, {**POLICY.meta, "obs_smoothing": 0.5})
    rows = _observations(40, seed=10)
    assert [filtered.act_one(r, 0) for r in rows.tolist()] == [int(twin.act(r[None, :], fish_ids=[0])[0]) for r in rows]
    with pytest.raises(ShoalError, match="an observation has 11 values, got 10"):
        POLICY.act_one(rows[0, :10].tolist(), 0)


def test_a_stopped_fish_gets_no_motion_error_at_any_batch_size():
    model = replace(ModelConfig(), obs_noise_mean_cm=0.0, obs_noise_std_cm=0.0)
    for n_envs in (1, 5):
        pool = Pool(3, n_envs=n_envs, seed=1, model=model, formation=Formation.make(3, 80.0))
        pool.reset()
        before, heading = pool.xy_cm.copy(), pool.heading_rad.copy()
        pool.step(np.full((n_envs, 3), -1))
        assert np.array_equal(pool.xy_cm, before) and np.array_equal(pool.heading_rad, heading)


def test_the_formation_in_force_is_made_once_and_follows_every_change():
    pool = Pool(3, seed=2)
    pool.reset()
    first = pool.formation()
    assert pool.formation() is first and first.radius_cm == float(pool.radius_cm[0])
    pool.reset()  # a new episode draws a new radius
    assert pool.formation() is not first and pool.formation().radius_cm == float(pool.radius_cm[0])
    pool.set_formation(Formation.make(3, 70.0, "isosceles_right"))
    assert pool.formation().radius_cm == 70.0 and pool.formation().name == "isosceles_right"
    assert pool.formation().slot_angles_rad == Formation.make(3, 70.0, "isosceles_right").slot_angles_rad


MAPPED_FILE = """
import sys
import time
from pathlib import Path
from agents import load_policy
policy = load_policy("default")
time.sleep(max(0.0, float(sys.argv[2]) - time.time()))  # every process shares at the same instant
policy.share_weights(Path(sys.argv[1]))
print(next(line.split(None, 5)[5].strip() + " inode " + line.split()[4]
           for line in open("/proc/self/maps") if sys.argv[1] in line))
"""
"""A fish process's share of the default's weights in folder argv[1] at time argv[2]: the file it maps, as
/proc/self/maps names it."""


def test_fish_processes_started_together_map_one_file(tmp_path):
    import subprocess
    import sys
    import time

    at = str(time.time() + 3.0)  # after every process has started and loaded its policy
    started = [subprocess.Popen([sys.executable, "-c", MAPPED_FILE, str(tmp_path), at], stdout=subprocess.PIPE,
                                text=True) for _ in range(4)]  # fmt: skip
    mapped = [p.communicate(timeout=120)[0].strip() for p in started]
    assert all(p.returncode == 0 for p in started)
    assert len(set(mapped)) == 1 and "(deleted)" not in mapped[0], mapped  # none maps a file another replaced
    assert [p.name for p in tmp_path.iterdir()] == [mapped[0].split(" inode")[0].rsplit("/", 1)[-1]]  # no temporary
