"""The tracker: filtered poses beat raw detections, identities hold, clutter steals no track, lost fish are reported."""

import json
import subprocess
import sys

import numpy as np
import pytest

from agents.classical import ClassicalController
from simhub import ModelConfig, Pool
from simhub.camera import CameraConfig, camera_frame
from simhub.formation import Formation
from simhub.geometry import signed_distance_to_circle
from simhub.wire.messages import CameraFrame, FormationMessage, StartPoses
from tracker.config import TrackerConfig
from tracker.files import read_detections
from tracker.node import TrackerNode
from tracker.score import rehearse
from tracker.tracker import Tracker

SHOAL = [sys.executable, "-m", "shoal"]


def closed_loop(n: int, steps: int, camera: CameraConfig, seed: int = 0):
    """The classical controller swims the pool; the camera sees it; the tracker follows from the start poses."""
    return rehearse(ClassicalController(), n, steps, camera, seed)


def test_filtered_positions_beat_the_raw_detections_and_identities_hold():
    summary, _ = closed_loop(6, 1500, CameraConfig(miss_rate=0.1, false_positive_rate=0.02))
    assert summary["rmse_cm"] <= 0.6 * summary["raw_rmse_cm"]
    assert summary["id_switches"] == 0 and summary["lost_frames"] == 0
    assert 0.5 < summary["nees"] < 8  # consistent: 2 would be ideal for a 2-d position


def test_the_camera_is_a_pure_function_of_seed_and_poses_and_shuffles():
    xy, h = np.array([[100.0, 100.0], [200.0, 100.0], [150.0, 50.0]]), np.zeros(3)
    cam = CameraConfig(miss_rate=0.0, false_positive_rate=0.0)
    a = camera_frame(1, 0, 5, np.arange(3), xy, h, cam, ModelConfig())
    b = camera_frame(1, 0, 5, np.arange(3), xy, h, cam, ModelConfig())
    assert a == b
    orders = {tuple(camera_frame(1, 0, k, np.arange(3), xy, h, cam, ModelConfig())[1]) for k in range(20)}
    assert len(orders) > 1  # the order of detections is not the order of fish
    errors = [np.hypot(d["x_cm"] - xy[f, 0], d["y_cm"] - xy[f, 1]) for d, f in zip(*a, strict=True)]
    assert all(2.0 < e < 6.0 for e in errors)  # e_O: about 4 cm


def test_a_burst_of_clutter_does_not_steal_a_track():
    tracker = Tracker()
    tracker.start(0, [100.0, 100.0], 0.0)
    tracker.start(1, [200.0, 100.0], np.pi)
    rng = np.random.default_rng(0)
    for k in range(60):
        x0 = 100.0 + 1.0 * k
        frame = [
            {"x_cm": x0 + rng.normal(0, 2), "y_cm": 100.0 + rng.normal(0, 2), "heading_rad": 0.0, "confidence": 0.9},
            {"x_cm": 200.0 - 1.0 * k, "y_cm": 100.0, "heading_rad": np.pi, "confidence": 0.9},
        ]
        if 20 <= k < 30:  # a burst: 30 false detections, some right next to fish 0 with wrong headings
            frame += [
                {"x_cm": x0 + rng.uniform(-25, 25), "y_cm": 100.0 + rng.uniform(-25, 25),
                 "heading_rad": float(rng.uniform(1.0, 5.0)), "confidence": 0.5}
                for _ in range(30)
            ]  # fmt: skip
            rng.shuffle(frame)
        tracker.step(frame)
    pose = tracker.poses()[0]
    assert pose.status == "tracking" and abs(pose.xy_cm[0] - 159.0) < 5 and abs(pose.xy_cm[1] - 100.0) < 5
    assert abs(pose.speed_cm_s - 25.0) < 10  # 1 cm a frame


def test_a_vanished_fish_is_reported_lost_and_re_acquired():
    tracker = Tracker(TrackerConfig(coast_limit=10))
    tracker.start(0, [100.0, 100.0], 0.0)
    tracker.start(1, [200.0, 150.0], 0.0)
    other = {"x_cm": 200.0, "y_cm": 150.0, "heading_rad": 0.0, "confidence": 1.0}
    for _ in range(5):
        tracker.step([{"x_cm": 100.0, "y_cm": 100.0, "heading_rad": 0.0, "confidence": 1.0}, other])
    statuses = [tracker.step([other])[0] for _ in range(15)]
    assert statuses[0] == "coasting" and statuses[-1] == "lost"
    back = tracker.step([{"x_cm": 104.0, "y_cm": 101.0, "heading_rad": 0.1, "confidence": 1.0}, other])
    assert back[0] == "tracking" and back[1] == "tracking"


def test_the_tracker_observes_with_the_simulators_own_observation_code():
    pool = Pool(3, formation=Formation.make(3, 80.0), seed=4)
    pool.reset()
    node = TrackerNode()
    node.start(StartPoses(0, 0.0, [0, 1, 2], pool.xy_cm[0].tolist(), pool.heading_rad[0].tolist()))
    exact = [{"x_cm": x, "y_cm": y, "heading_rad": h, "confidence": 1.0}
             for (x, y), h in zip(pool.xy_cm[0].tolist(), pool.heading_rad[0].tolist(), strict=True)]  # fmt: skip
    _, observations = node.on_frame(CameraFrame(0, 0.0, exact))
    poses = node.tracker.poses()
    xy = node.dithered(np.array([p.xy_cm for p in poses]), 0)[None]
    heading = np.array([p.heading_rad for p in poses])[None]
    values, _ = pool.observe_poses(xy, heading)
    assert [o.values for o in observations] == values[0].tolist()


def precise_camera_loop(dither_cm: float, steps: int = 1500, seed: int = 0) -> float:
    """The classical controller swims 3 fish on R_C = 80 cm, observed through the tracker from exact detections (a
    camera far better than e_O); its steady mean squared distance to the circle, cm^2."""
    pool = Pool(3, formation=Formation.make(3, 80.0), seed=seed)
    pool.reset()
    node = TrackerNode(TrackerConfig(observation_dither_cm=dither_cm))
    node.formation = FormationMessage(0.0, list(pool.centre_cm[0]), 80.0, None, "equal")
    node.start(StartPoses(0, 0.0, [0, 1, 2], pool.xy_cm[0].tolist(), pool.heading_rad[0].tolist()))
    controller, squared = ClassicalController(), []
    for k in range(steps):
        exact = [{"x_cm": x, "y_cm": y, "heading_rad": h, "confidence": 1.0}
                 for (x, y), h in zip(pool.xy_cm[0].tolist(), pool.heading_rad[0].tolist(), strict=True)]  # fmt: skip
        observations = node.on_frame(CameraFrame(k, k / 25, exact))[1]
        pool.step(controller.act(np.array([o.values for o in observations]))[None])
        if k >= steps // 2:
            squared.append(signed_distance_to_circle(pool.xy_cm[0], pool.centre_cm[0], 80.0) ** 2)
    return float(np.mean(squared))


def test_the_dither_gives_a_precise_camera_the_noise_the_controllers_were_made_for():
    """On exact positions the controllers' discrete turns settle on biased orbits (docs/tracker.md, "Dither")."""
    with_dither, without = precise_camera_loop(4.0), precise_camera_loop(0.0)
    assert with_dither < 0.8 * without  # 5.2 against 8.4 cm^2 here; the shipped policy 2.6 against 7.8 (the bench)
    node = TrackerNode()
    xy = np.array([[100.0, 100.0], [150.0, 120.0]])
    np.testing.assert_array_equal(node.dithered(xy, 7), node.dithered(xy, 7))  # a replay observes the same
    offsets = np.concatenate([np.hypot(*(node.dithered(xy, k) - xy).T) for k in range(500)])
    assert abs(offsets.mean() - 4.0) < 0.1 and 0.4 < offsets.std() < 0.6  # e_O's magnitude, N(4, 0.5) cm
    np.testing.assert_array_equal(TrackerNode(TrackerConfig(observation_dither_cm=0.0)).dithered(xy, 7), xy)


def test_bad_detections_are_dropped_and_counted(tmp_path):
    tracker = Tracker()
    tracker.start(0, [100.0, 100.0], 0.0)
    tracker.step([{"x_cm": 5000.0, "y_cm": 100.0, "heading_rad": None, "confidence": 1.0}])
    assert tracker.dropped == {"outside-pool": 1}
    lines = tmp_path / "frames.jsonl"
    good = CameraFrame(0, 1.0, [{"x_cm": 1.0, "y_cm": 2.0, "heading_rad": None, "confidence": 1.0}]).to_dict()
    lines.write_text(
        "\n".join([json.dumps(good), "not json", '{"frame": 1, "stamp": 1, "detections": [{"x_cm": NaN}]}'])
    )
    assert [f.frame for f in read_detections(lines)] == [0]
    csv = tmp_path / "frames.csv"
    csv.write_text("frame,stamp,x_cm,y_cm,heading_rad,confidence\n0,0,1,2,,1\n0,0,nan,2,0,1\n1,0.04,3,4,0.5,0.9\n")
    frames = read_detections(csv)
    assert [len(f.detections) for f in frames] == [1, 1] and frames[1].detections[0]["heading_rad"] == 0.5


def test_tracking_a_detections_file_on_the_command_line(tmp_path):
    start = tmp_path / "start.json"
    start.write_text(json.dumps({"fish": [7], "xy_cm": [[50.0, 50.0]], "heading_rad": [0.0]}))
    frames = tmp_path / "frames.jsonl"

    def frame(k: int) -> str:
        detection = {"x_cm": 50.0 + k, "y_cm": 50.0, "heading_rad": 0.0, "confidence": 1.0}
        return json.dumps(CameraFrame(k, k * 0.04, [detection]).to_dict())

    frames.write_text("\n".join(frame(k) for k in range(30)))
    out = tmp_path / "poses.jsonl"
    run = subprocess.run([*SHOAL, "tracker", "--detections", str(frames), "--start", str(start), "-o", str(out)],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 0, run.stderr
    poses = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(poses) == 30 and poses[-1]["fish"] == [7] and abs(poses[-1]["xy_cm"][0][0] - 79.0) < 3


@pytest.mark.parametrize("source", ["tracker"])
def test_launch_with_the_tracker_in_the_loop_reports_tracking_figures(source):
    out = subprocess.run(
        [*SHOAL, "launch", "--fish", "3", "--policy", "classical", "--steps", "150", "--source", source, "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout)
    tracking = summary["tracking"]
    assert set(tracking) >= {"rmse_cm", "raw_rmse_cm", "heading_rmse_rad", "id_switches", "nees"}
    assert tracking["rmse_cm"] < tracking["raw_rmse_cm"] and tracking["id_switches"] == 0
    assert summary["steps"] == 150 and summary["missing_actions"] == 0 and summary["results"]


def test_a_lost_fish_gets_no_observations_and_the_others_carry_on():
    node = TrackerNode(TrackerConfig(coast_limit=5))
    start = [[100.0, 100.0], [200.0, 100.0], [150.0, 150.0]]
    node.start(StartPoses(0, 0.0, [0, 1, 2], start, [0.0, 0.0, 0.0]))
    seen = [{"x_cm": x, "y_cm": y, "heading_rad": 0.0, "confidence": 1.0} for x, y in start]
    for k in range(3):
        _, observations = node.on_frame(CameraFrame(k, 0.0, seen))
        assert [o.fish for o in observations] == [0, 1, 2]
    for k in range(3, 12):  # fish 2 vanishes
        tracked, observations = node.on_frame(CameraFrame(k, 0.0, seen[:2]))
    assert tracked.status == ["tracking", "tracking", "lost"]
    assert [o.fish for o in observations] == [0, 1] and observations[0].neighbours == [1, 1]


def test_a_frame_that_overtakes_the_start_poses_is_tracked_once_they_come():
    """Start poses and frames travel on different keys: the first frame may come first, and is not lost."""
    from shoal.launch import free_endpoint
    from simhub.wire.session import open_session, zenoh_config
    from tracker.node import TrackerLoop

    start = [[100.0, 100.0], [200.0, 100.0], [150.0, 150.0]]
    seen = [{"x_cm": x, "y_cm": y, "heading_rad": 0.0, "confidence": 1.0} for x, y in start]
    with open_session(zenoh_config("peer", listen=[free_endpoint()]), "test") as session:
        loop = TrackerLoop(session, TrackerNode())
        loop.handle("frame", CameraFrame(0, 0.0, seen).encode())
        assert loop.frames == 0 and loop.held is not None  # nothing to track it with yet
        loop.handle("start", StartPoses(0, 0.0, [0, 1, 2], start, [0.0, 0.0, 0.0]).encode())
        assert loop.frames == 1 and loop.held is None
        loop.handle("frame", CameraFrame(1, 0.0, seen).encode())
        assert loop.frames == 2
        for sub in loop.subscribers:
            sub.undeclare()
