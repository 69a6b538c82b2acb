"""The hub and the controller without the network: membership, formation, safe stop, message checks."""

import numpy as np
import pytest

from agents.classical import ClassicalController
from agents.controller import FishController
from simhub import Pool, run_episode
from simhub.actions import STOP
from simhub.core import join_pose
from simhub.errors import ShoalError
from simhub.formation import Formation
from simhub.hub import HubSettings
from simhub.swarm import SwarmSettings, SwarmSim
from simhub.wire.cpg import SAFE_STOP
from simhub.wire.messages import FishObservation, FormationMessage
from simhub.wire.schema import MessageError


def drive(sim: SwarmSim, policy, steps: int) -> None:
    for _ in range(steps):
        msgs = sim.observations(0.0)
        obs = np.array([m.values for m in msgs])
        actions = policy.act(obs)
        sim.advance({m.fish: int(a) for m, a in zip(msgs, actions, strict=True)})


def test_the_hub_pool_is_the_offline_episode_bit_for_bit():
    sim = SwarmSim(SwarmSettings(seed=4, radius_cm=80.0))
    sim.set_members([0, 1, 2])
    drive(sim, ClassicalController(), 120)
    offline = run_episode(ClassicalController(), 3, 120, seed=4, radius_cm=80.0)
    assert sim.rows() == offline.rows()
    assert np.array_equal(sim.segment().poses, offline.poses)


def test_membership_order_at_step_zero_does_not_change_the_start():
    a, b = SwarmSim(SwarmSettings(seed=1)), SwarmSim(SwarmSettings(seed=1))
    a.set_members([0, 2])
    a.set_members([0, 1, 2])
    b.set_members([0, 1, 2])
    assert np.array_equal(a.pool.xy_cm, b.pool.xy_cm)


def test_a_joining_fish_starts_at_its_documented_spot_and_the_others_keep_their_poses():
    sim = SwarmSim(SwarmSettings(seed=3, radius_cm=70.0))
    sim.set_members([0, 1])
    drive(sim, ClassicalController(), 10)
    before = sim.pool.xy_cm[0].copy()
    assert sim.set_members([0, 1, 5])
    xy, heading = join_pose(3, 5, np.array([150.0, 100.0]), 70.0, sim.settings.task)
    assert np.array_equal(sim.pool.xy_cm[0, :2], before)
    assert np.array_equal(sim.pool.xy_cm[0, 2], xy) and sim.pool.heading_rad[0, 2] == heading
    assert sim.resolved_formation().n_fish == 3  # re-spaced for three
    assert sim.step == 10 and sim.pool.step_count[0] == 10


def test_a_leaving_fish_takes_its_slot_away_and_one_fish_waits():
    sim = SwarmSim(SwarmSettings())
    sim.set_members([0, 1, 2])
    drive(sim, ClassicalController(), 5)
    sim.set_members([0, 2])
    assert sim.members == [0, 2] and sim.resolved_formation().n_fish == 2
    kept = sim.true_poses()[2][0]
    sim.set_members([2])
    assert sim.pool is None  # the task needs two fish
    sim.set_members([2, 3])
    assert np.array_equal(sim.pool.xy_cm[0, 0], kept)


def test_a_new_formation_is_in_force_from_the_next_observation():
    sim = SwarmSim(SwarmSettings(radius_cm=80.0))
    sim.set_members([0, 1, 2])
    old = sim.observations(0.0)[0].values
    spec = FormationMessage(0.0, [150.0, 100.0], 60.0, [0.0, np.pi / 2, np.pi], "custom")
    assert sim.set_formation(spec)
    assert not sim.set_formation(spec)  # the same one again changes nothing
    new = sim.observations(0.0)[0].values
    assert new[2] != old[2]  # d_i is measured to the new circle
    assert sim.pool.formation(0) == Formation(60.0, (0.0, np.pi / 2, np.pi))


def test_slots_that_do_not_fit_the_fish_count_fall_back_to_equal_spacing():
    sim = SwarmSim(SwarmSettings())
    sim.set_members([0, 1, 2, 3])
    sim.set_formation(FormationMessage(0.0, [150.0, 100.0], 70.0, [0.0, 1.0, 2.0], "custom"))
    assert sim.resolved_formation().n_fish == 4 and sim.resolved_formation().radius_cm == 70.0


def test_a_missing_action_is_the_safe_stop_and_a_stopped_fish_does_not_move():
    sim = SwarmSim(SwarmSettings(seed=2))
    sim.set_members([0, 1, 2])
    before = sim.pool.xy_cm[0].copy()
    applied, late = sim.advance({0: 7, 1: 7})
    assert applied == [7, 7, STOP] and late == [2]
    assert np.array_equal(sim.pool.xy_cm[0, 2], before[2])
    assert not np.array_equal(sim.pool.xy_cm[0, 0], before[0])


def test_stopping_one_fish_leaves_the_others_noise_and_motion_unchanged():
    a = Pool(3, seed=5, formation=Formation.make(3, 80.0))
    b = Pool(3, seed=5, formation=Formation.make(3, 80.0))
    a.reset(), b.reset()
    a.step(np.array([[3, 3, 3]]))
    b.step(np.array([[3, 3, STOP]]))
    assert np.array_equal(a.xy_cm[0, :2], b.xy_cm[0, :2])


def test_settings_refuse_bad_values_in_one_line():
    for bad in ({"mode": "fast"}, {"hz": 0}, {"min_fish": 1}, {"steps": 0}):
        with pytest.raises(ShoalError) as info:
            HubSettings(**bad)
        assert "\n" not in str(info.value)
    for bad in ({"seed": -1}, {"radius_cm": 0.0}):
        with pytest.raises(ShoalError) as info:
            SwarmSettings(**bad)
        assert "\n" not in str(info.value)


def obs(fish: int, step: int, layout: int = 1) -> FishObservation:
    return FishObservation(fish, step, 0.0, layout, [0.0, 0.1, 5.0, 50, 50, 0.1, 0.2, 0.3, 0.4, 50, 50], [1, 2])


def test_the_controller_answers_its_own_fresh_observations_only():
    c = FishController(3, ClassicalController())
    a = c.on_observation(obs(3, 0))
    assert a.fish == 3 and a.step == 0 and 0 <= a.action < 15 and a.source == "policy"
    assert c.on_observation(obs(3, 1)).step == 1
    for bad, reason in ((obs(4, 2), "other-fish"), (obs(3, 1), "stale"), (obs(3, 2, layout=2), "layout")):
        with pytest.raises(MessageError) as info:
            c.on_observation(bad)
        assert info.value.reason == reason
    assert c.last_step == 1
    assert c.on_observation(obs(3, 0)).step == 0  # step 0 again: a new run
    safe = c.safe_action()
    assert safe.action == SAFE_STOP and safe.source == "watchdog" and safe.cpg["amplitude_rad"] == [0.0] * 3


def test_the_default_policy_picks_the_stream_of_the_fish_id():
    from agents.registry import load_policy

    policy = load_policy("default")
    values = obs(0, 0).values
    direct = [int(policy.act(np.array([values]), fish_ids=[i])[0]) for i in range(6)]
    via = [FishController(i, load_policy("default")).on_observation(obs(i, 0)).action for i in range(6)]
    assert via == direct


def test_a_run_reduced_as_it_goes_gives_the_rows_of_its_poses_across_blocks():
    """The hub without --plot keeps per-step error sums, not poses: the same ROWs, near-collisions across blocks."""
    rng = np.random.default_rng(3)
    kept, reduced = SwarmSim(SwarmSettings(seed=2)), SwarmSim(SwarmSettings(seed=2, keep_poses=False))
    for sim in (kept, reduced):
        sim.set_members(list(range(8)))
    for _ in range(3 * 250 + 17):  # three full blocks and a partial one
        actions = {f: int(a) for f, a in zip(range(8), rng.integers(0, 15, 8), strict=True)}
        kept.advance(actions)
        reduced.advance(actions)
    episode = kept.segment()
    assert reduced.segment() is None and episode is not None
    assert reduced.rows() == kept.rows() == episode.rows()
    assert episode.rows()[0]["collisions"] > 0  # random actions crowd the pool: onsets span the block edges
    assert len(reduced._segment.tracking_step_sum) == 3 * 250 + 18
